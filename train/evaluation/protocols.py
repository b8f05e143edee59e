"""The field's evaluation protocols on 14 (or 17) LSP/H36M joints: the math.

Inputs are metres, outputs mm.  Conventions (those of SPIN's evaluation, which
PARE, CLIFF and their successors reuse):

* **joints**: the 14 LSP joints (R/L ankle, knee, hip, wrist, elbow, shoulder,
  neck, head); the ground truth's head is the H36M head (SPIN joint 18), and a
  prediction's come from a (17, V) Human3.6M regressor on its mesh
  (:func:`h36m_regressor_rows`) or, for a body model without one, from the
  model's own joints of the same names;
* **MPJPE**: both skeletons minus their own pelvis (the H36M pelvis: SPIN joint 14,
  regressor row 0), mean joint distance;
* **PA-MPJPE**: after a per-sample similarity Procrustes fit (no reflections,
  :func:`train.evaluation.metrics.procrustes_align`);
* **PVE**: meshes minus their own pelvis, mean vertex distance (same topology only);
* **PCK / AUC** (MPI-INF-3DHP): share of joints within 150 mm after pelvis
  alignment; AUC = mean PCK over the thresholds 0, 5, ..., 150 mm;
* **Human3.6M P2**: the frontal camera only (:data:`H36M_FRONTAL_CAMERA`), when a
  file holds several cameras; P1: every camera.

Unlabelled ground-truth joints (confidence 0) are left out of every metric.
"""
from __future__ import annotations

from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch

from train.evaluation.metrics import MM, procrustes_align

__all__ = ["PROTOCOLS", "H36M_FRONTAL_CAMERA", "PCK_THRESHOLD_MM", "AUC_THRESHOLDS_MM", "LSP14_NAMES",
           "joint_errors", "protocol_metrics", "pck_counts", "auc_counts", "frontal_rows",
           "h36m_regressor_rows", "aggregate"]

PROTOCOLS = ("h36m-p1", "h36m-p2", "3dpw", "3dhp", "none")
#: Human3.6M's frontal camera as the protocol-2 files of HMR / SPIN hold it (the fourth of
#: the usual order 54138969, 55011271, 58860488, 60457274)
H36M_FRONTAL_CAMERA = "60457274"
PCK_THRESHOLD_MM = 150.0
AUC_THRESHOLDS_MM = np.linspace(0.0, 150.0, 31)
LSP14_NAMES = ["R_ankle", "R_knee", "R_hip", "L_hip", "L_knee", "L_ankle", "R_wrist", "R_elbow",
               "R_shoulder", "L_shoulder", "L_elbow", "L_wrist", "neck", "head"]
#: rows of a Human3.6M-17 regressor in its usual naming (0 pelvis, 1-3 R leg, 4-6 L leg,
#: 7 spine, 8 thorax, 9 neck/nose, 10 head, 11-13 L arm, 14-16 R arm)
_H36M_LEGS = ((1, 2, 3), (4, 5, 6))    # hip, knee, ankle
_H36M_ARMS = ((14, 15, 16), (11, 12, 13))  # shoulder, elbow, wrist


def joint_errors(pred: np.ndarray, gt: np.ndarray, pred_root: np.ndarray, gt_root: np.ndarray) -> np.ndarray:
    """(N, J, 3) x2, (N, 3) x2 -> (N, J) mm distances after subtracting each skeleton's root."""
    d = (pred - pred_root[:, None]) - (gt - gt_root[:, None])
    return np.linalg.norm(d, axis=-1) * MM


def pa_joint_errors(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(N, J) mm distances after the per-sample Procrustes fit on the labelled joints."""
    p = torch.from_numpy(np.ascontiguousarray(pred, np.float64))
    g = torch.from_numpy(np.ascontiguousarray(gt, np.float64))
    aligned = procrustes_align(p, g, torch.from_numpy(mask.astype(np.float64))).numpy()
    return np.linalg.norm(aligned - gt, axis=-1) * MM


def _masked_mean(err: np.ndarray, mask: np.ndarray) -> np.ndarray:
    m = mask.astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(m.sum(1) > 0, (err * m).sum(1) / m.sum(1), np.nan)


def pck_counts(err_mm: np.ndarray, mask: np.ndarray,
               threshold: float = PCK_THRESHOLD_MM) -> Tuple[np.ndarray, np.ndarray]:
    """(N, J) errors and labels -> per-sample (joints within ``threshold``, labelled joints).

    A joint counts as correct when its error is <= the threshold (Mehta et al.'s PCK).
    """
    m = mask.astype(bool)
    return ((err_mm <= threshold) & m).sum(1).astype(np.float64), m.sum(1).astype(np.float64)


def auc_counts(err_mm: np.ndarray, mask: np.ndarray, thresholds: Sequence[float] = AUC_THRESHOLDS_MM):
    """Per-sample (sum over thresholds of the correct joints / number of thresholds, labelled joints)."""
    ok = np.zeros(len(err_mm))
    for t in thresholds:
        ok += pck_counts(err_mm, mask, t)[0]
    return ok / len(thresholds), mask.astype(bool).sum(1).astype(np.float64)


def protocol_metrics(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray, pred_root: np.ndarray,
                     gt_root: np.ndarray, pck: bool = False) -> Dict[str, np.ndarray]:
    """Per-sample values: ``mpjpe``, ``pa_mpjpe`` (mm, NaN without labelled joints) and, with ``pck``,
    the counts ``pck``/``auc`` (correct) and ``pa_pck``/``pa_auc`` with ``joints`` (labelled) for pooling.

    The numpy form of :mod:`train.evaluation.metrics`' MPJPE / PA-MPJPE (the same Procrustes fit)
    with each skeleton's own root given, as the protocols need; tested equal to the torch metrics.
    """
    err = joint_errors(pred, gt, pred_root, gt_root)
    pa = pa_joint_errors(pred, gt, mask)
    out = {"mpjpe": _masked_mean(err, mask), "pa_mpjpe": _masked_mean(pa, mask)}
    if pck:
        out["pck"], out["joints"] = pck_counts(err, mask)
        out["auc"], _ = auc_counts(err, mask)
        out["pa_pck"], _ = pck_counts(pa, mask)
        out["pa_auc"], _ = auc_counts(pa, mask)
    return out


def vertex_errors(pred_v: np.ndarray, gt_v: np.ndarray, pred_root: np.ndarray, gt_root: np.ndarray) -> np.ndarray:
    """Per-sample PVE (mm): (N, V, 3) meshes minus their (N, 3) roots."""
    return np.linalg.norm((pred_v - pred_root[:, None]) - (gt_v - gt_root[:, None]), axis=-1).mean(1) * MM


def frontal_rows(cameras: Sequence[str], frontal: str = H36M_FRONTAL_CAMERA) -> np.ndarray:
    """(N,) bool: Human3.6M P2's rows; every row when the file holds at most one camera."""
    cams = np.asarray(list(cameras), dtype=str)
    if len(set(cams.tolist()) - {""}) <= 1:
        return np.ones(len(cams), bool)
    return cams == str(frontal)


def h36m_regressor_rows(regressor: np.ndarray, template: np.ndarray) -> Tuple[List[int], List[int], str]:
    """Rows of a (17, V) Human3.6M regressor for the 14 LSP joints and 3DHP's 17, sides checked.

    Public copies of ``J_regressor_h36m.npy`` differ by a left/right swap of the legs (SPIN's
    is swapped against the usual naming), so the sides are read from the geometry: on the
    model's rest mesh (``template`` (V, 3), body or camera frame: x is the body's left in
    both) the left joints lie at +x.  Returns (LSP-14 rows, J17 rows, a note on what was found).
    """
    reg = np.asarray(regressor, np.float64)
    if reg.ndim != 2 or reg.shape[0] != 17 or reg.shape[1] != len(template):
        raise ValueError(f"J_regressor_h36m should be (17, {len(template)}), found {reg.shape}")
    joints = reg @ np.asarray(template, np.float64)
    notes = []

    def sides(pairs, what):
        a, b = pairs  # (right, left) in the usual naming
        if joints[list(a), 0].mean() > joints[list(b), 0].mean():  # "right" rows at +x: they are the left side
            notes.append(f"{what} rows swapped against the usual naming (taken by position)")
            return b, a
        return a, b

    (r_hip, r_knee, r_ank), (l_hip, l_knee, l_ank) = sides(_H36M_LEGS, "leg")
    (r_sho, r_elb, r_wri), (l_sho, l_elb, l_wri) = sides(_H36M_ARMS, "arm")
    lsp = [r_ank, r_knee, r_hip, l_hip, l_knee, l_ank, r_wri, r_elb, r_sho, l_sho, l_elb, l_wri, 8, 10]
    return lsp, lsp + [0, 7, 9], "; ".join(notes) or "usual row order"


def aggregate(per_sample: Dict[str, np.ndarray], rows: Optional[np.ndarray] = None) -> Dict[str, float]:
    """Means over samples (mm) and pooled PCK / AUC (%) of the samples ``rows`` (default all)."""
    sel = slice(None) if rows is None else rows
    out: Dict[str, float] = {}
    for k in ("mpjpe", "pa_mpjpe", "pve"):
        if k in per_sample:
            v = per_sample[k][sel]
            v = v[np.isfinite(v)]
            if len(v):
                out[k] = float(v.mean())
    if "joints" in per_sample:
        n = per_sample["joints"][sel].sum()
        for k in ("pck", "auc", "pa_pck", "pa_auc"):
            if n > 0:
                out[k] = float(100.0 * per_sample[k][sel].sum() / n)
    v = per_sample["mpjpe"][sel]
    out["count"] = int(np.isfinite(v).sum())
    return out
