"""On-the-fly augmentation of samples in normalised crop coordinates.

Applied on top of what the shards already hold (the shards carry the paper's
rotation and jitter recipe).  All operations keep the sample self-consistent:

* **flip** (probability ``flip_prob``): mirror the crop, x_n -> -x_n and X -> -X
  in the camera frame, swap left/right keypoints, joints and (with a vertex
  mirror map) vertices, tx -> -tx; images are mirrored too;
* **crop-level similarity** (``shift_px``, ``scale_min/max``): x_n -> c x_n + d
  applied to the input, the target 2D, the camera (s -> c s,
  t -> t + d / (c s)) and the image alike;
* **input-only noise** (``noise_px`` Gaussian per keypoint) and **dropout**
  (``dropout``: the keypoint's x, y and confidence become 0).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Optional, Sequence

import numpy as np

__all__ = ["FlipMaps", "vertex_mirror_map", "augment_sample", "is_identity"]


def vertex_mirror_map(template: np.ndarray, tol: float = 0.01) -> Optional[np.ndarray]:
    """Vertex i -> its mirror image (x -> -x) on a left/right symmetric template.

    Returns ``None`` when the template is not symmetric within ``tol`` metres
    (then flipped samples drop their vertices rather than train on wrong ones).
    """
    from scipy.spatial import cKDTree

    v = np.asarray(template, np.float64)
    mirrored = v * np.array([-1.0, 1.0, 1.0])
    d, idx = cKDTree(v).query(mirrored)
    if np.quantile(d, 0.99) > tol:
        return None
    return idx.astype(np.int64)


@dataclass
class FlipMaps:
    keypoints: Optional[Sequence[int]] = None
    joints: Optional[Sequence[int]] = None
    vertices: Optional[np.ndarray] = None


def is_identity(aug) -> bool:
    return aug is None or (
        aug.flip_prob == 0 and aug.shift_px == 0 and aug.scale_min == 1 and aug.scale_max == 1
        and aug.noise_px == 0 and aug.dropout == 0
    )


def _warp_image(img: np.ndarray, c: float, dx: float, dy: float, flip: bool) -> np.ndarray:
    """Apply x_n -> c * (flip ? -x_n : x_n) + d to an HxWxC crop."""
    import cv2

    h, w = img.shape[:2]
    f = -1.0 if flip else 1.0
    # u' = (c f (2u/w - 1) + d + 1) w / 2 = c f u + (1 - c f + d) w / 2
    m = np.array([[c * f, 0.0, (1 - c * f + dx) * w / 2], [0.0, c, (1 - c + dy) * h / 2]], np.float64)
    if flip and c == 1 and dx == 0 and dy == 0:
        return np.ascontiguousarray(img[:, ::-1])
    return cv2.warpAffine(img, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)


def augment_sample(sample: Dict, aug, rng: np.random.Generator, flip_maps: Optional[FlipMaps] = None,
                   crop_size: float = 224.0) -> Dict:
    """Augment ``sample`` in place (and return it); ``image``, if any, is HxWx3 uint8 here."""
    if is_identity(aug) or rng is None:
        return sample
    s = sample
    flip = aug.flip_prob > 0 and rng.random() < aug.flip_prob
    c = float(rng.uniform(aug.scale_min, aug.scale_max)) if aug.scale_max > aug.scale_min else float(aug.scale_min)
    d = rng.uniform(-aug.shift_px, aug.shift_px, 2) * (2.0 / crop_size) if aug.shift_px > 0 else np.zeros(2)
    fm = flip_maps or FlipMaps()

    if flip:
        kperm = fm.keypoints if fm.keypoints is not None else list(range(s["keypoints_2d"].shape[0]))
        for k in ("keypoints_2d", "keypoints_2d_target", "keypoint_visibility", "keypoints_3d"):
            if k in s:
                s[k] = s[k][kperm].copy()
        for k in ("keypoints_2d", "keypoints_2d_target", "keypoints_3d"):
            if k in s:
                s[k][:, 0] *= -1
        if "joints_3d" in s:
            jperm = fm.joints if fm.joints is not None else list(range(s["joints_3d"].shape[0]))
            s["joints_3d"] = s["joints_3d"][jperm].copy()
            s["joints_3d"][:, 0] *= -1
        if "vertices" in s:
            if fm.vertices is None:
                s.pop("vertices")
                s["has_vertices"] = np.float32(0)
            else:
                s["vertices"] = s["vertices"][fm.vertices].copy()
                s["vertices"][:, 0] *= -1
        if "camera" in s:
            s["camera"] = s["camera"].copy()
            s["camera"][1] *= -1

    if c != 1.0 or d.any():
        kp = s["keypoints_2d"]
        seen = kp[:, 2:3] > 0
        kp[:, :2] = np.where(seen, kp[:, :2] * c + d, kp[:, :2])
        if "keypoints_2d_target" in s:
            s["keypoints_2d_target"] = s["keypoints_2d_target"] * c + d
        if "camera" in s:
            sc, tx, ty = s["camera"]
            s["camera"] = np.array([sc * c, tx + d[0] / (c * sc), ty + d[1] / (c * sc)], np.float32)

    if "image" in s and (flip or c != 1.0 or d.any()):
        s["image"] = _warp_image(s["image"], c, float(d[0]), float(d[1]), flip)

    kp = s["keypoints_2d"]
    if aug.noise_px > 0:
        noise = rng.normal(0.0, aug.noise_px * 2.0 / crop_size, (kp.shape[0], 2)).astype(np.float32)
        kp[:, :2] = np.where(kp[:, 2:3] > 0, kp[:, :2] + noise, kp[:, :2])
    if aug.dropout > 0:
        drop = rng.random(kp.shape[0]) < aug.dropout
        kp[drop] = 0.0
    s["keypoints_2d"] = kp.astype(np.float32)
    return s
