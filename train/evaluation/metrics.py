"""Evaluation metrics: MPJPE, PA-MPJPE, PVE (inputs in metres, results in mm).

Conventions
-----------
* **MPJPE**: both skeletons are root-aligned first (the root joint, or the mean
  of several joints such as the two hips for 14-joint H36M/LSP sets, is moved
  to the origin), then the mean Euclidean joint error.
* **PA-MPJPE**: per-sample Procrustes alignment of the prediction onto the
  ground truth (translation, rotation, isotropic scale; the rotation is kept
  proper, i.e. reflections are not allowed: the "reflection fix"), then MPJPE
  without further alignment.
* **Surface** (a mesh against the true one, same faces): ``faces_turned``, the percentage of
  faces whose normal is turned by more than 90 degrees from the true face's (spikes and folds;
  the meshes as given, no alignment), and ``edges_stretched``, the percentage of edges whose
  length is off by more than a factor exp(0.35) = 1.42 either way (|log length ratio| > 0.35).
* **PVE**: mean per-vertex Euclidean error after subtracting the given
  per-sample root of each mesh (METRO practice: the pelvis regressed from
  that mesh, e.g. ``out.joints[:, 0]`` / the ground-truth pelvis); without
  roots the meshes are compared as they are.

All functions accept (B, N, 3) tensors and an optional (B, N) mask of valid
joints, and return the per-sample values (B,) with ``reduction="none"`` or
their mean (default).
"""
from __future__ import annotations

import math
from typing import Optional, Sequence, Union

import torch

__all__ = ["root_center", "procrustes_align", "mpjpe", "pa_mpjpe", "pve", "MM", "mesh_edges", "face_normals",
           "faces_turned", "edge_log_ratio", "edges_stretched"]

MM = 1000.0  # metres -> millimetres
Root = Union[int, Sequence[int], None]


def root_center(x: torch.Tensor, root: Root) -> torch.Tensor:
    """Subtract the root joint (int) or the mean of several joints (sequence); None: unchanged."""
    if root is None:
        return x
    if isinstance(root, int):
        return x - x[:, root:root + 1]
    idx = torch.as_tensor(list(root), dtype=torch.long, device=x.device)
    return x - x.index_select(1, idx).mean(dim=1, keepdim=True)


def _reduce(per_sample: torch.Tensor, reduction: str) -> torch.Tensor:
    if reduction == "none":
        return per_sample
    if reduction == "mean":
        return per_sample.mean()
    raise ValueError(f"reduction must be 'mean' or 'none', got {reduction!r}")


def _per_sample_error(pred, gt, mask) -> torch.Tensor:
    err = torch.linalg.norm(pred - gt, dim=-1)  # (B, N)
    if mask is None:
        return err.mean(dim=1)
    m = mask.to(err.dtype)
    return (err * m).sum(1) / m.sum(1).clamp_min(1e-12)


def procrustes_align(pred: torch.Tensor, gt: torch.Tensor, mask: Optional[torch.Tensor] = None) -> torch.Tensor:
    """Similarity transform (s, R, t) of each ``pred`` onto ``gt``, applied to ``pred``.

    Batched Umeyama/Kabsch: R = V Z U^T from the SVD of the 3x3 covariance with
    Z = diag(1, 1, sign det(V U^T)) (no reflections), s = tr(R K) / var(pred).
    Computed in float64; masked joints take no part in the fit.
    """
    dtype = pred.dtype
    x, y = pred.double(), gt.double()
    if mask is None:
        w = torch.ones(x.shape[:2], dtype=torch.float64, device=x.device)
    else:
        w = mask.to(torch.float64)
    wsum = w.sum(1, keepdim=True).clamp_min(1e-12)[..., None]   # (B, 1, 1)
    mu_x = (w[..., None] * x).sum(1, keepdim=True) / wsum
    mu_y = (w[..., None] * y).sum(1, keepdim=True) / wsum
    x0, y0 = x - mu_x, y - mu_y
    var_x = (w[..., None] * x0 ** 2).sum(dim=(1, 2))            # (B,)
    k = torch.einsum("bn,bni,bnj->bij", w, x0, y0)               # (B, 3, 3) = X0^T W Y0
    u, s, vh = torch.linalg.svd(k)
    v = vh.transpose(1, 2)
    d = torch.sign(torch.linalg.det(v @ u.transpose(1, 2)))
    d = torch.where(d == 0, torch.ones_like(d), d)
    z = torch.diag_embed(torch.stack([torch.ones_like(d), torch.ones_like(d), d], dim=-1))
    r = v @ z @ u.transpose(1, 2)                                # rotates pred onto gt: y ~ s R x
    scale = torch.einsum("bii->b", r @ k) / var_x.clamp_min(1e-12)
    aligned = scale[:, None, None] * (x0 @ r.transpose(1, 2)) + mu_y
    return aligned.to(dtype)


def mpjpe(pred, gt, root: Root = 0, mask=None, reduction: str = "mean", unit: float = MM) -> torch.Tensor:
    """Root-aligned mean per-joint position error (mm for inputs in metres)."""
    e = _per_sample_error(root_center(pred, root), root_center(gt, root), mask)
    return _reduce(e * unit, reduction)


def pa_mpjpe(pred, gt, mask=None, reduction: str = "mean", unit: float = MM) -> torch.Tensor:
    """MPJPE after per-sample Procrustes alignment (scale + proper rotation + translation)."""
    e = _per_sample_error(procrustes_align(pred, gt, mask), gt, mask)
    return _reduce(e * unit, reduction)


def pve(
    pred_vertices: torch.Tensor,
    gt_vertices: torch.Tensor,
    pred_root: Optional[torch.Tensor] = None,
    gt_root: Optional[torch.Tensor] = None,
    reduction: str = "mean",
    unit: float = MM,
) -> torch.Tensor:
    """Per-vertex error; ``pred_root`` / ``gt_root`` (B, 3) are subtracted when given."""
    p, g = pred_vertices, gt_vertices
    if pred_root is not None:
        p = p - pred_root[:, None, :]
    if gt_root is not None:
        g = g - gt_root[:, None, :]
    return _reduce(_per_sample_error(p, g, None) * unit, reduction)


def mesh_edges(faces: torch.Tensor) -> torch.Tensor:
    """(F, 3) triangles -> (E, 2) int64 unique undirected edges (smaller index first)."""
    f = torch.as_tensor(faces, dtype=torch.long)
    e = torch.cat([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], 0)
    e = torch.sort(e, dim=1).values
    return torch.unique(e[e[:, 0] != e[:, 1]], dim=0)


def face_normals(vertices: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """(B, V, 3), (F, 3) -> (B, F, 3) unnormalised normals (cross product of two edges)."""
    f = torch.as_tensor(faces, dtype=torch.long, device=vertices.device)
    a, b, c = (vertices[:, f[:, k]] for k in range(3))
    return torch.linalg.cross(b - a, c - a)


def faces_turned(pred: torch.Tensor, gt: torch.Tensor, faces: torch.Tensor, max_angle_deg: float = 90.0,
                 reduction: str = "mean", chunk: int = 64) -> torch.Tensor:
    """Percentage of faces whose normal is turned by more than ``max_angle_deg`` from the true face's.

    pred, gt (B, V, 3) in one frame; faces (F, 3).  Faces degenerate in the truth are left out.
    ``chunk`` bodies at a time (a full mesh's face arrays for a batch of 512 would be gigabytes).
    """
    cos_max = math.cos(math.radians(max_angle_deg))
    out = []
    for s in range(0, pred.shape[0], chunk):
        n_p, n_g = face_normals(pred[s:s + chunk].float(), faces), face_normals(gt[s:s + chunk].float(), faces)
        len_g = torch.linalg.norm(n_g, dim=-1)
        ok = len_g > 1e-12
        cos = (n_p * n_g).sum(-1) / (torch.linalg.norm(n_p, dim=-1) * len_g).clamp_min(1e-30)
        turned = (cos < cos_max) & ok
        out.append(100.0 * turned.sum(1).double() / ok.sum(1).clamp_min(1).double())
    pct = torch.cat(out) if out else pred.new_zeros(0, dtype=torch.float64)
    return _reduce(pct.to(pred.dtype), reduction)


def edge_log_ratio(pred: torch.Tensor, gt: torch.Tensor, edges: torch.Tensor) -> torch.Tensor:
    """(B, E) |log(predicted edge length / true edge length)|; edges (E, 2) from :func:`mesh_edges`."""
    e = torch.as_tensor(edges, dtype=torch.long, device=pred.device)
    lp = torch.linalg.norm(pred[:, e[:, 0]] - pred[:, e[:, 1]], dim=-1)
    lg = torch.linalg.norm(gt[:, e[:, 0]] - gt[:, e[:, 1]], dim=-1)
    return torch.abs(torch.log(lp.clamp_min(1e-12) / lg.clamp_min(1e-12)))


def edges_stretched(pred: torch.Tensor, gt: torch.Tensor, edges: torch.Tensor, max_log_ratio: float = 0.35,
                    reduction: str = "mean", chunk: int = 64) -> torch.Tensor:
    """Percentage of edges with |log length ratio| above ``max_log_ratio`` (below 1 % = its 99th
    percentile under the threshold). pred, gt (B, V, 3); edges (E, 2); ``chunk`` bodies at a time."""
    out = [100.0 * (edge_log_ratio(pred[s:s + chunk], gt[s:s + chunk], edges) > max_log_ratio).double().mean(1)
           for s in range(0, pred.shape[0], chunk)]
    pct = torch.cat(out) if out else pred.new_zeros(0, dtype=torch.float64)
    return _reduce(pct.to(pred.dtype), reduction)
