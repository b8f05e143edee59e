"""What an overlay PNG shows besides the meshes: 2D keypoints, a legend, a side view.

* the input 2D keypoints (the file's, those with confidence > 0; dots) and the model's
  keypoints re-projected through its camera (``Predictions.keypoints_2d``; crosses),
  each joined by the COCO-17 skeleton, in two colours named by a legend; the model's
  are drawn first, so where the two agree a dot sits in the middle of a cross;
* a side view: the meshes turned by 90 degrees about the vertical image axis (each
  about its own pelvis, the camera's y axis), rendered with the same cameras on grey, so
  depth errors (a leaning torso, a bent knee seen flat) show.
"""
from __future__ import annotations

from typing import Sequence, Tuple

import numpy as np

from smpl_layer.keypoints import COCO17_EDGES

__all__ = ["INPUT_COLOR", "MODEL_COLOR", "draw_keypoints", "draw_legend", "side_view_vertices", "side_panel"]

SIDE_TITLE = "side view: turned 90 deg about the vertical axis"

INPUT_COLOR = (40, 200, 60)    # RGB: the input keypoints
MODEL_COLOR = (230, 40, 200)   # RGB: the model's re-projected keypoints
SIDE_BACKGROUND = (0.55, 0.55, 0.58)
_SHIFT = 2  # cv2 drawing at quarter-pixel positions


def _thickness(shape) -> int:
    return max(1, int(round(max(shape[:2]) / 400)))


def draw_keypoints(image: np.ndarray, xy: np.ndarray, shown: np.ndarray, color: Tuple[int, int, int],
                   marker: str = "dot") -> np.ndarray:
    """(H, W, 3) uint8 RGB, (K, 2) pixels, (K,) bool -> the image with the skeleton drawn (a copy)."""
    import cv2

    out = np.ascontiguousarray(image.copy())
    t = _thickness(out.shape)
    one = 1 << _SHIFT
    p = np.round(np.asarray(xy, np.float64) * one).astype(np.int64)
    for a, b in COCO17_EDGES:
        if shown[a] and shown[b]:
            cv2.line(out, tuple(map(int, p[a])), tuple(map(int, p[b])), color, t, cv2.LINE_AA, _SHIFT)
    for k in np.flatnonzero(shown):
        c = tuple(map(int, p[k]))
        if marker == "dot":
            cv2.circle(out, c, (t + 1) * one, color, -1, cv2.LINE_AA, _SHIFT)
        else:  # a cross larger than a dot: a dot drawn on it leaves its arms showing
            r = (2 * t + 2) * one
            for d in ((r, r), (r, -r)):
                cv2.line(out, (c[0] - d[0], c[1] - d[1]), (c[0] + d[0], c[1] + d[1]), color, t + 1, cv2.LINE_AA,
                         _SHIFT)
    return out


def draw_legend(image: np.ndarray, entries: Sequence[Tuple[str, Tuple[int, int, int]]]) -> np.ndarray:
    """A box in the top-left corner naming each colour (a copy of the (H, W, 3) uint8 image); colour None: text only."""
    import cv2

    out = np.ascontiguousarray(image.copy())
    scale = max(0.4, max(out.shape[:2]) / 1400)
    t = max(1, int(round(scale * 1.5)))
    line_h = int(26 * scale) + 6
    width = int(max(cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, t)[0][0] for text, _ in entries))
    box_w, box_h = width + line_h + 16, line_h * len(entries) + 8
    region = out[4:4 + box_h, 4:4 + box_w].astype(np.float32)
    out[4:4 + box_h, 4:4 + box_w] = (0.35 * region + 0.65 * 255).astype(np.uint8)
    for i, (text, color) in enumerate(entries):
        y = 4 + 4 + i * line_h
        if color is not None:
            cv2.rectangle(out, (10, y + 4), (10 + line_h - 10, y + line_h - 6), color, -1)
        cv2.putText(out, text, (10 + line_h, y + line_h - 8), cv2.FONT_HERSHEY_SIMPLEX, scale, (20, 20, 20), t,
                    cv2.LINE_AA)
    return out


def side_view_vertices(vertices: np.ndarray) -> np.ndarray:
    """(P, V, 3) camera-frame meshes, pelvis at the origin -> the same turned by +90 deg about the camera's y axis.

    Ry(90): (x, y, z) -> (z, y, -x): a person facing the camera is seen from their left.
    """
    v = np.asarray(vertices, np.float32)
    return np.stack([v[..., 2], v[..., 1], -v[..., 0]], axis=-1)


def side_panel(vertices: np.ndarray, faces: np.ndarray, cameras_px: np.ndarray, size: Tuple[int, int]) -> np.ndarray:
    """(P, V, 3), (F, 3), (P, 3) image-pixel cameras, (H, W) -> (H, W, 3) uint8 side view of every mesh."""
    from synth.render.crops import render_shaded, render_silhouettes

    h, w = size
    out = np.broadcast_to(np.asarray(SIDE_BACKGROUND, np.float32) * 255, (h, w, 3)).copy()
    turned = side_view_vertices(vertices)
    for p in np.argsort(cameras_px[:, 0], kind="stable"):
        v, cam = turned[p:p + 1], cameras_px[p:p + 1]
        shaded = render_shaded(v, faces, cam, (h, w))[0]
        mask = render_silhouettes(v, faces, cam, (h, w))[0]
        out[mask] = shaded[mask]
    return draw_legend(np.clip(out + 0.5, 0, 255).astype(np.uint8), [(SIDE_TITLE, None)])
