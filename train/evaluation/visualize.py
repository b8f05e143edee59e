"""A PNG of a few validation predictions next to the ground truth.

One row per sample: the 2D input keypoints over the target 2D and the
prediction's projection; the 3D skeleton from the front and from the side
(ground truth green, prediction red); and, when the sample has a mesh, the
predicted and true meshes rendered through the project's renderer
(``synth.render.crops.render_shaded``; skipped if offscreen GL is unavailable).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from smpl_layer.keypoints import SMPL_PARENTS
from train.data.collate import collate, move_to
from train.evaluation.figures import pyplot, save_figure

__all__ = ["plot_predictions"]

SMPL24_PARENTS = SMPL_PARENTS


def _skeleton(ax, j, parents, color, dims):
    a, b = dims
    if parents is not None:
        for i, p in enumerate(parents):
            if p >= 0:
                ax.plot([j[i, a], j[p, a]], [j[i, b], j[p, b]], color=color, lw=1.5)
    ax.scatter(j[:, a], j[:, b], s=6, color=color)


def _render_pair(task, pred_v, gt_v, size=160):
    try:
        from synth.render.crops import render_shaded
    except Exception:
        return None
    faces = task.assets.faces.numpy() if hasattr(task, "assets") else None
    if faces is None:
        return None
    both = np.stack([pred_v, gt_v]).astype(np.float32)
    ext = np.ptp(gt_v[:, :2], axis=0).max() + 1e-6
    s = 0.85 * size / ext
    centre = 0.5 * (gt_v[:, :2].max(0) + gt_v[:, :2].min(0))
    cam = np.array([s, size / (2 * s) - centre[0], size / (2 * s) - centre[1]], np.float32)
    try:
        return render_shaded(both, faces, np.stack([cam, cam]), size)
    except Exception:
        return None


@torch.no_grad()
def plot_predictions(task, model, dataset, device, path, n: int = 4, seed: int = 0) -> Path:
    plt = pyplot()

    # evenly spread samples over the first source: fixed across validations, no RNG
    size = dataset.sizes[0]
    idx = np.linspace(0, size - 1, min(n, size)).astype(int)
    samples = [dataset[(0, int(i), -1, 0)] for i in idx]
    batch = move_to(collate(samples), device)
    was = model.training
    model.eval()
    try:
        out = task.forward(model, batch)
        preds = task.predictions(out)
    finally:
        model.train(was)
    branch = "fused" if "fused" in preds else next(iter(preds))
    pj = preds[branch]["joints"].float().cpu().numpy()
    pv = preds[branch].get("vertices")
    pv = pv.float().cpu().numpy() if pv is not None else None
    gj = batch["joints_3d"].cpu().numpy() if "joints_3d" in batch else None
    root = getattr(task, "root_index", 0)
    parents = SMPL24_PARENTS if pj.shape[1] == 24 else None
    has_mesh = pv is not None and "vertices" in batch and bool((batch["has_vertices"] > 0).any())
    cols = 5 if has_mesh else 3
    fig, axes = plt.subplots(len(samples), cols, figsize=(2.6 * cols, 2.6 * len(samples)), squeeze=False)
    for r in range(len(samples)):
        kp = batch["keypoints_2d"][r].cpu().numpy()
        ax = axes[r, 0]
        if "keypoints_2d_target" in batch:
            t = batch["keypoints_2d_target"][r].cpu().numpy()
            ax.scatter(t[:, 0], t[:, 1], s=14, facecolors="none", edgecolors="g", label="target")
        seen = kp[:, 2] > 0
        ax.scatter(kp[seen, 0], kp[seen, 1], s=6, c="b", label="input")
        ax.set_xlim(-1, 1), ax.set_ylim(1, -1), ax.set_aspect("equal"), ax.set_xticks([]), ax.set_yticks([])
        ax.set_title(f"{batch['sequence'][r]}"[-24:], fontsize=7)
        p = pj[r] - pj[r, root]
        for c, dims, name in ((1, (0, 1), "front"), (2, (2, 1), "side")):
            ax = axes[r, c]
            if gj is not None and batch["has_3d"][r] > 0:
                _skeleton(ax, gj[r] - gj[r, root], parents, "g", dims)
            _skeleton(ax, p, parents, "r", dims)
            ax.invert_yaxis(), ax.set_aspect("equal"), ax.set_xticks([]), ax.set_yticks([])
            ax.set_title(name, fontsize=7)
        if has_mesh:
            imgs = None
            if batch["has_vertices"][r] > 0:
                gv = batch["vertices"][r].cpu().numpy()
                imgs = _render_pair(task, pv[r] - pj[r, root] + gj[r, root], gv)
            for c, k in ((3, 0), (4, 1)):
                ax = axes[r, c]
                ax.axis("off")
                if imgs is not None:
                    ax.imshow(imgs[k])
                    ax.set_title("mesh: " + ("prediction" if k == 0 else "truth"), fontsize=7)
    fig.suptitle("green: ground truth, red: prediction", fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path, dpi=80)
