"""Evaluation: MPJPE, PA-MPJPE, PVE (mm) and the surface metrics (% faces turned, % edges
stretched) per branch, overall, per source and per sequence.

Per-sample values come from :mod:`train.evaluation.metrics` (root-aligned MPJPE, Procrustes
PA-MPJPE, root-relative PVE) for every branch the task predicts (``kp``,
``img`` - only on samples with an image -, ``fused``), on samples that carry
3D joints (``has_3d``) and, for PVE, a mesh (``has_vertices``).  Under DDP each
rank evaluates its share and the sums are all-reduced (per-sequence tables are
kept per process; ``xformer eval`` runs single-process).
"""
from __future__ import annotations

from collections import defaultdict
from typing import Dict, Optional, Sequence

import numpy as np
import torch

from train.data.collate import move_to
from train.engine.distributed import all_reduce_sum

__all__ = ["evaluate", "batch_metrics"]

METRICS = ("mpjpe", "pa_mpjpe", "pve", "faces_turned", "edges_stretched")


def batch_metrics(pred: Dict, batch: Dict, root: int = 0,
                  joint_subset: Optional[Sequence[int]] = None) -> Dict[str, torch.Tensor]:
    """{metric: (B,) values (NaN where the sample lacks the label)} for one branch on a collated batch.

    The torch metrics of :mod:`train.evaluation.metrics` on the trainer's batches (root joint
    ``root``, unlabelled joints NaN); :func:`train.evaluation.protocols.protocol_metrics` is the
    numpy counterpart for the field's files (explicit pelvis roots, PCK), tested equal to these.
    """
    from train.evaluation.metrics import edges_stretched, faces_turned, mpjpe, pa_mpjpe, pve

    gt_j = batch["joints_3d"].float()
    labelled = torch.isfinite(gt_j).all(-1)  # NaN rows: joints without a label (the field's npz files)
    gt_j = torch.nan_to_num(gt_j)
    pj = pred["joints"].float()
    b = pj.shape[0]
    valid = batch["has_3d"] > 0
    if "rows" in pred:
        valid = valid & pred["rows"].to(torch.bool)
    nan = torch.full((b,), float("nan"), device=pj.device)
    pr, gr = pj[:, root], gt_j[:, root]
    if joint_subset is not None:
        idx = torch.as_tensor(list(joint_subset), device=pj.device)
        pj_e, gt_e, lab_e = pj.index_select(1, idx), gt_j.index_select(1, idx), labelled.index_select(1, idx)
        sub = list(joint_subset)
        if root in sub:
            r = sub.index(root)
        elif 1 in sub and 2 in sub:  # SMPL hips: LSP/H36M-14 sets are centred on the mid-hip
            r = [sub.index(1), sub.index(2)]
        else:
            r = None
    else:
        pj_e, gt_e, lab_e, r = pj, gt_j, labelled, root
    out = {
        "mpjpe": torch.where(valid, mpjpe(pj_e, gt_e, root=r, mask=lab_e, reduction="none"), nan),
        "pa_mpjpe": torch.where(valid, pa_mpjpe(pj_e, gt_e, mask=lab_e, reduction="none"), nan),
    }
    pv = pred.get("vertices")
    if pv is not None and "vertices" in batch:
        vmask = valid & (batch["has_vertices"] > 0)
        gv = batch["vertices"].float()
        if pred.get("root_weights") is not None:  # (V,) pelvis regressor: each mesh's own pelvis
            w = pred["root_weights"].float()
            pr, gr = torch.einsum("v,bvc->bc", w, pv.float()), torch.einsum("v,bvc->bc", w, gv)
        e = pve(pv.float(), gv, pred_root=pr, gt_root=gr, reduction="none")
        out["pve"] = torch.where(vmask, e, nan)
        if pred.get("faces") is not None:  # surface quality against the true mesh
            turned = faces_turned(pv.float() - pr[:, None], gv - gr[:, None], pred["faces"], reduction="none")
            out["faces_turned"] = torch.where(vmask, turned, nan)
            out["edges_stretched"] = torch.where(vmask, edges_stretched(pv.float(), gv, pred["edges"],
                                                                        reduction="none"), nan)
    else:
        out["pve"] = nan
    return out


@torch.no_grad()
def evaluate(task, model, loader, device, source_names: Optional[Sequence[str]] = None,
             per_sequence: bool = False, joint_subset: Optional[Sequence[int]] = None,
             max_batches: int = 0, progress: bool = False) -> Dict:
    """Run ``model`` over ``loader``; returns {"summary": flat dict, "branches": ..., "sources": ...}.

    ``progress``: a bar over the batches (the command line's; the trainer's validation has its own)."""
    was_training = model.training
    model.eval()
    names = list(source_names) if source_names is not None else list(getattr(loader.dataset, "names", []))
    n_src = max(1, len(names))
    # sums[branch][metric] -> (n_src, 2) [sum, count] per source
    sums: Dict[str, Dict[str, torch.Tensor]] = defaultdict(lambda: {m: torch.zeros(n_src, 2, dtype=torch.float64)
                                                                    for m in METRICS})
    seq: Dict = defaultdict(lambda: defaultdict(lambda: np.zeros(2)))
    root = getattr(task, "root_index", 0)
    from synth.progress import progress_bar

    try:
        for bi, batch in enumerate(progress_bar(loader, desc="eval", unit="batch", enabled=progress)):
            if max_batches and bi >= max_batches:
                break
            batch = move_to(batch, device)
            out = task.forward(model, batch)
            preds = task.predictions(out)
            src = batch["source"].long().cpu()
            for branch, pred in preds.items():
                vals = batch_metrics(pred, batch, root, joint_subset)
                for m, v in vals.items():
                    v = v.double().cpu()
                    ok = torch.isfinite(v)
                    acc = sums[branch][m]
                    acc[:, 0].index_add_(0, src[ok], v[ok])
                    acc[:, 1].index_add_(0, src[ok], torch.ones(int(ok.sum()), dtype=torch.float64))
                    if per_sequence:
                        seqs = batch.get("sequence") or [""] * len(v)
                        for s_name, sv, good in zip(seqs, v.tolist(), ok.tolist()):
                            if good:
                                seq[(branch, m)][s_name] += (sv, 1)
    finally:
        model.train(was_training)

    branches: Dict = {}
    sources: Dict = {}
    summary: Dict[str, float] = {}
    for branch in sorted(sums):
        branches[branch] = {}
        for m in METRICS:
            acc = all_reduce_sum(sums[branch][m].clone())
            tot_s, tot_n = float(acc[:, 0].sum()), float(acc[:, 1].sum())
            if tot_n == 0:
                continue
            val = tot_s / tot_n
            branches[branch][m] = val
            summary[f"{branch}/{m}"] = val
            for i in range(n_src):
                if acc[i, 1] > 0:
                    nm = names[i] if i < len(names) else str(i)
                    sources.setdefault(nm, {}).setdefault(branch, {})[m] = float(acc[i, 0] / acc[i, 1])
        branches[branch]["count"] = int(sums[branch]["mpjpe"][:, 1].sum())
    # top-level metrics: the fused output when there is one, else the keypoint branch
    top = "fused" if "fused" in branches else ("kp" if "kp" in branches else next(iter(branches), None))
    if top:
        for m in METRICS:
            if m in branches[top]:
                summary[m] = branches[top][m]
    result = {"summary": summary, "branches": branches, "sources": sources}
    if per_sequence:
        result["sequences"] = {
            f"{b}/{m}": {s: float(v[0] / v[1]) for s, v in sorted(d.items())} for (b, m), d in sorted(seq.items())
        }
    return result
