"""Run a checkpoint over one of the field's npz files under a protocol (:mod:`train.evaluation.protocols`).

The network's input is the file's 2D (``part`` on the network's keypoints, in the
file's crop) and, with an image root, the image crop (``decoded`` feeds the keypoint
branch the keypoints decoded from the heatmaps instead, i.e. from the image alone).
Predicted evaluation joints come from a user's ``J_regressor_h36m.npy`` on the
predicted mesh when given (SMPL-topology checkpoints, the field's practice), else
from the network's own joints of the same names (open body model: an
approximation, said in the result).  The ground truth is ``S`` or, for files
without it (3DPW), the gendered SMPL mesh of ``pose``/``shape`` through the same
regressor, which needs the user's licensed SMPL model files.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional

import numpy as np
import torch

from train.data.collate import collate, move_to
from train.data.spin_npz import J17_FROM_SPIN24, LSP14_FROM_SPIN24, PELVIS, SpinNpzSource, group_rows, name_mapping
from train.evaluation.protocols import (
    H36M_FRONTAL_CAMERA,
    LSP14_NAMES,
    PROTOCOLS,
    aggregate,
    frontal_rows,
    h36m_regressor_rows,
    protocol_metrics,
    vertex_errors,
)
from train.model.inference import fast_inference

__all__ = ["ProtocolOptions", "evaluate_protocol", "ProtocolError"]

_PELVIS_ROW = 0  # H36M regressor row of the pelvis


class ProtocolError(ValueError):
    pass


@dataclass
class ProtocolOptions:
    protocol: str = "none"
    frontal_camera: str = H36M_FRONTAL_CAMERA
    batch_size: int = 128
    j_regressor: Optional[np.ndarray] = None          # (17, V) Human3.6M regressor of the user
    smpl: Optional[Callable[[str], object]] = None    # gender 'm' | 'f' | 'n' -> smpl_layer.BodyModel
    device: str = "cpu"
    notes: List[str] = field(default_factory=list)
    progress: bool = False                             # a bar over the batches


def _prediction_joints(task, opts: ProtocolOptions, want17: bool):
    """(how to get the evaluation joints from a prediction, description)."""
    assets = getattr(task, "assets", None)
    if opts.j_regressor is not None:
        if assets is None or opts.j_regressor.shape[1] != assets.num_vertices:
            v = None if assets is None else assets.num_vertices
            raise ProtocolError(f"J_regressor_h36m has {opts.j_regressor.shape[1]} columns, the checkpoint's mesh "
                                f"{v} vertices (an SMPL regressor needs an SMPL-topology checkpoint)")
        lsp, j17, note = h36m_regressor_rows(opts.j_regressor, assets.template_vertices.numpy())
        rows = j17 if want17 else lsp
        reg = torch.as_tensor(opts.j_regressor)

        def pick(joints, vertices):
            j = torch.einsum("jv,bvc->bjc", reg.to(vertices), vertices)
            return j[:, rows].cpu().numpy().astype(np.float64), j[:, _PELVIS_ROW].cpu().numpy().astype(np.float64)
        return pick, f"Human3.6M regressor on the predicted mesh ({note})", len(rows)
    names = list(getattr(assets, "joint_names", None) or [])
    m = name_mapping(LSP14_NAMES, names) if names else np.full(14, -1)
    if (m < 0).any():
        raise ProtocolError("the checkpoint's joints lack some of the 14 LSP joints "
                            f"({[n for n, i in zip(LSP14_NAMES, m) if i < 0]}); pass --j-regressor")
    root = int(getattr(task, "root_index", 0))

    def pick(joints, vertices):
        j = joints.cpu().numpy().astype(np.float64)
        return j[:, m], j[:, root]
    note = ("the checkpoint's own joints of the same names stand in for the Human3.6M regressor "
            "(e.g. the open body model's SMPL-like joints: not the benchmark's joint definitions)")
    return pick, note, 14


def _ground_truth(src: SpinNpzSource, rows: np.ndarray, opts: ProtocolOptions, want17: bool):
    """(gt (B, J, 3), labelled (B, J), gt root (B, 3), gt vertices or None) of ``rows``."""
    a = src.arrays
    if a.S is not None:
        s = a.S[rows]
        sel = J17_FROM_SPIN24 if want17 else LSP14_FROM_SPIN24
        conf = s[..., 3] > 0
        hips = 0.5 * (s[:, 2, :3] + s[:, 3, :3])
        root = np.where(conf[:, PELVIS, None], s[:, PELVIS, :3], hips)
        lab = conf[:, sel] & (conf[:, PELVIS] | (conf[:, 2] & conf[:, 3]))[:, None]
        return s[:, sel, :3], lab, root, None
    if a.pose is None:
        raise ProtocolError(f"{a.path}: no 'S' and no 'pose'/'shape': nothing to evaluate against")
    if opts.smpl is None or opts.j_regressor is None:
        raise ProtocolError(f"{a.path} has no 'S': its 3D comes from the SMPL parameters, which needs your "
                            "licensed SMPL model (--smpl-model) and J_regressor_h36m.npy (--j-regressor)")
    genders = a.gender[rows] if a.gender is not None else np.full(len(rows), "n")
    verts = None
    for g in np.unique(genders):
        body = opts.smpl(str(g))
        sel = np.nonzero(genders == g)[0]
        out = body(a.pose[rows[sel]].astype(np.float32), a.shape[rows[sel]].astype(np.float32))
        if verts is None:
            verts = np.zeros((len(rows),) + out.vertices.shape[1:], np.float64)
        verts[sel] = out.vertices
    if opts.j_regressor.shape[1] != verts.shape[1]:
        raise ProtocolError(f"J_regressor_h36m has {opts.j_regressor.shape[1]} columns, the SMPL model "
                            f"{verts.shape[1]} vertices")
    lsp, j17, _ = h36m_regressor_rows(opts.j_regressor, opts.smpl("n").v_template)
    j = np.einsum("jv,bvc->bjc", opts.j_regressor, verts)
    sel = j17 if want17 else lsp
    lab = np.broadcast_to(a.has_smpl[rows][:, None], (len(rows), len(sel))).copy()
    return j[:, sel], lab, j[:, _PELVIS_ROW], verts


_ORDER_NAMES = {"h36m17": "Human3.6M's", "3dhp17": "MPI-INF-3DHP's"}


def _joint_order_notes(a, want17: bool) -> List[str]:
    """What a 17-joint file holds of the protocol's joints (those it lacks are left out, unlabelled)."""
    if a.joint_order == "spin24" or a.S is None:
        return []
    sel = J17_FROM_SPIN24 if want17 else LSP14_FROM_SPIN24
    held = (a.S[:, sel, 3] > 0).any(0)
    note = f"{_ORDER_NAMES[a.joint_order]} 17-joint order: {int(held.sum())} of the {len(sel)} evaluation joints"
    if not held.all():
        from train.data.spin_npz import SPIN24_NAMES

        note += f" (no {', '.join(SPIN24_NAMES[j] for j, h in zip(sel, held) if not h)})"
    return [note]


@torch.no_grad()
def evaluate_protocol(task, src: SpinNpzSource, opts: ProtocolOptions, name: str = "") -> Dict:
    """Metrics of ``task`` on ``src`` under ``opts.protocol``: overall and per action / sequence."""
    if opts.protocol not in PROTOCOLS:
        raise ProtocolError(f"unknown protocol {opts.protocol!r}; one of {', '.join(PROTOCOLS)}")
    want17 = opts.protocol == "3dhp" and opts.j_regressor is not None
    pick, pred_note, n_joints = _prediction_joints(task, opts, want17)
    notes = list(opts.notes) + [f"prediction joints: {pred_note}"]
    if opts.protocol == "3dhp" and not want17:
        notes.append("MPI-INF-3DHP on the 14 LSP joints (its 17 need the Human3.6M regressor)")
    notes += _joint_order_notes(src.arrays, want17)
    rows = np.arange(len(src))
    cams = [i.camera for i in src.info]
    if opts.protocol == "h36m-p2":
        keep = frontal_rows(cams, opts.frontal_camera)
        if len(set(cams) - {""}) > 1:
            notes.append(f"protocol 2: camera {opts.frontal_camera} only ({int(keep.sum())} of {len(keep)} rows)")
        else:
            notes.append("protocol 2: the file holds one camera; all rows used")
        rows = rows[keep]
    if len(rows) == 0:
        raise ProtocolError(f"{src.arrays.path}: no rows left for {opts.protocol} (frontal camera "
                            f"{opts.frontal_camera} absent?)")
    device = torch.device(opts.device)
    task.model.eval()
    model = fast_inference(task.model)
    pck = opts.protocol == "3dhp"
    acc: Dict[str, List[np.ndarray]] = {}
    pve_note = None
    from synth.progress import progress_bar

    for start in progress_bar(range(0, len(rows), opts.batch_size), desc=f"eval {name or src.name}", unit="batch",
                              enabled=opts.progress):
        r = rows[start:start + opts.batch_size]
        batch = move_to(collate([src.get(int(i)) for i in r]), device)
        out = task.forward(model, batch)
        pred = task.predictions(out)
        branch = pred.get("fused") or pred.get("kp")
        pj, proot = pick(branch["joints"], branch.get("vertices"))
        gt, lab, groot, gt_v = _ground_truth(src, r, opts, want17)
        vals = protocol_metrics(pj, gt, lab, proot, groot, pck=pck)
        if opts.protocol == "3dpw":
            pv = branch.get("vertices")
            if gt_v is None:
                pve_note = "PVE needs SMPL ground truth (pose/shape) and --smpl-model"
            elif pv is None or pv.shape[1] != gt_v.shape[1]:
                pve_note = "PVE needs a checkpoint on the SMPL mesh (this one predicts another topology)"
            else:
                pv = pv.cpu().numpy().astype(np.float64)
                vals["pve"] = vertex_errors(pv, gt_v, proot, groot)
        for k, v in vals.items():
            acc.setdefault(k, []).append(v)
    per = {k: np.concatenate(v) for k, v in acc.items()}
    if pve_note:
        notes.append(pve_note)
        per.pop("pve", None)
    groups_of = [src.info[int(i)].group for i in rows]
    by = "action" if any(src.info[int(i)].camera for i in rows[:1]) else "sequence"
    groups = {g: aggregate(per, idx) for g, idx in group_rows(groups_of).items() if g}
    return {"protocol": opts.protocol, "data": name or src.name, "file": src.arrays.path,
            "joints": n_joints, "metrics": aggregate(per), "group_by": by, "groups": groups, "notes": notes}
