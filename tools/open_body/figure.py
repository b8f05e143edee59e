"""Picture of the open body model for the docs (matplotlib, no GL).

    python -m tools.open_body.figure --out docs/img/open_body.png

Painter's-algorithm orthographic renders: the T-pose with its skeleton, a
side view, and a few shapes.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from smpl_layer.rotations import rot_y
from tools.open_body.skeleton import SMPL_PARENTS


def view(points: np.ndarray, yaw_deg: float) -> np.ndarray:
    """Rotate about y by yaw so the camera (looking down -z) sees that side."""
    return points @ rot_y(np.radians(yaw_deg)).T


def draw_mesh(ax, verts, faces, color=(0.75, 0.78, 0.85)):
    from matplotlib.collections import PolyCollection

    tri = verts[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
    keep = n[:, 2] > 0  # front-facing
    tri, n = tri[keep], n[keep]
    order = np.argsort(tri[:, :, 2].mean(1))  # far first
    light = np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8])
    shade = 0.35 + 0.65 * np.clip(n[order] @ light, 0, 1)
    colors = np.clip(np.array(color)[None] * shade[:, None], 0, 1)
    ax.add_collection(PolyCollection(tri[order, :, :2], facecolors=colors, edgecolors="none"))


def draw_skeleton(ax, joints):
    for j, p in enumerate(SMPL_PARENTS):
        if p >= 0:
            ax.plot(*joints[[p, j], :2].T, color="crimson", lw=1.2, zorder=3)
    ax.scatter(joints[:, 0], joints[:, 1], s=6, color="k", zorder=4)


def panel(ax, model, betas=None, pose=None, yaw=0.0, skeleton=False, title="", color=(0.75, 0.78, 0.85)):
    betas = np.zeros((1, 10), np.float32) if betas is None else np.asarray(betas, np.float32)[None]
    pose = np.zeros((1, 72), np.float32) if pose is None else np.asarray(pose, np.float32)[None]
    out = model(pose, betas)
    v, j = view(out.vertices[0], yaw), view(out.joints[0], yaw)
    if skeleton:
        draw_mesh(ax, v, model.faces, color=(0.85, 0.87, 0.92))
        draw_skeleton(ax, j)
    else:
        draw_mesh(ax, v, model.faces, color=color)
    ax.set_aspect("equal")
    ax.set_xlim(-1.05, 1.05)
    ax.set_ylim(-1.2, 1.05)
    ax.axis("off")
    ax.set_title(title, fontsize=8)


def sitting_pose() -> np.ndarray:
    p = np.zeros((24, 3))
    p[[1, 2], 0], p[[4, 5], 0] = -1.57, 1.57
    p[16, 2], p[17, 2] = -1.2, 1.2
    return p.reshape(-1)


def main(argv=None) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from smpl_layer import BodyModel

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("docs/img/open_body.png"))
    args = ap.parse_args(argv)
    neutral, male, female = (BodyModel.load(n) for n in ("open", "open-male", "open-female"))
    e = np.eye(10)
    panels = [
        (neutral, None, None, 0, True, "neutral, betas 0: T-pose + joints"),
        (neutral, None, None, 90, True, "left side view (front +z to the right)"),
        (neutral, -2 * e[0], None, 0, False, "beta0 = -2"),
        (neutral, 2 * e[0], None, 0, False, "beta0 = +2"),
        (neutral, 2 * e[1], None, 0, False, "beta1 = +2"),
        (male, None, None, 0, False, "open-male"),
        (female, None, None, 0, False, "open-female"),
        (neutral, None, sitting_pose(), 60, False, "sitting (no correctives)"),
    ]
    fig, axes = plt.subplots(2, 4, figsize=(10, 6), dpi=110)
    for ax, (m, b, p, yaw, sk, title) in zip(axes.ravel(), panels):
        panel(ax, m, b, p, yaw, sk, title)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out)
    print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
