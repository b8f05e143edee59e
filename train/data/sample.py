"""The training sample: what every source returns and what the losses read.

A sample is a dict of numpy arrays (collated into tensors by
:func:`train.data.collate.collate`).  Coordinates follow docs/conventions.md:
2D keypoints are *normalised crop coordinates* ``x_n = 2 u / W - 1`` (u the
continuous pixel coordinate, so -1/+1 are the crop's outer edges); 3D is the
camera frame (x right, y down, z forward), root-relative, metres.

=====================  ===========  ==========================================
key                    shape/dtype  meaning
=====================  ===========  ==========================================
keypoints_2d           (K,3) f32    network input: x_n, y_n, confidence in [0,1]
                                    (0 = missing; its x, y are then 0)
keypoints_2d_target    (K,2) f32    exact 2D keypoints (targets of L_proj, L_map)
keypoint_visibility    (K,)  f32    1 where the target 2D is valid
joints_3d              (J,3) f32    root-relative joints (zeros when absent)
keypoints_3d           (K,3) f32    root-relative 3D keypoints (zeros when absent)
vertices               (V,3) f32    root-relative mesh (zeros when absent)
camera                 (3,)  f32    weak perspective in normalised coordinates:
                                    x_n = s (X + tx), y_n = s (Y + ty)
image                  (3,H,W) f32  normalised RGB crop (zeros when absent)
has_image, has_2d,     ()    f32    what the sample carries; the loss masks
has_3d, has_vertices,               follow from these (and the visibility)
has_camera
source                 ()    i64    index of the source in the mixture
sequence               str          source/sequence name (per-sequence eval)
=====================  ===========  ==========================================
"""
from __future__ import annotations

from typing import Dict, Optional

import numpy as np

__all__ = [
    "FLAG_KEYS",
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "pixels_to_normalized",
    "normalized_to_pixels",
    "camera_pixels_to_normalized",
    "camera_normalized_to_pixels",
    "make_sample",
]

FLAG_KEYS = ("has_image", "has_2d", "has_3d", "has_vertices", "has_camera")
IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], np.float32)


def pixels_to_normalized(uv: np.ndarray, size) -> np.ndarray:
    """Crop pixels (continuous, pixel centres at c + 0.5) -> [-1, 1]: x_n = 2u/W - 1."""
    w, h = (size, size) if np.isscalar(size) else size
    out = np.array(uv, dtype=np.float32, copy=True)
    out[..., 0] = 2.0 * out[..., 0] / w - 1.0
    out[..., 1] = 2.0 * out[..., 1] / h - 1.0
    return out


def normalized_to_pixels(xy: np.ndarray, size) -> np.ndarray:
    w, h = (size, size) if np.isscalar(size) else size
    out = np.array(xy, dtype=np.float32, copy=True)
    out[..., 0] = (out[..., 0] + 1.0) * (0.5 * w)
    out[..., 1] = (out[..., 1] + 1.0) * (0.5 * h)
    return out


def camera_pixels_to_normalized(cam: np.ndarray, size: float) -> np.ndarray:
    """(s, tx, ty) of ``u = s (X + tx)`` in pixels -> the same in normalised coordinates.

    x_n = 2u/W - 1 = s_n (X + tx - W / (2 s)) with s_n = 2 s / W (square crops).
    """
    cam = np.asarray(cam, dtype=np.float32)
    s = cam[..., 0]
    half = 0.5 * float(size)
    return np.stack([s / half, cam[..., 1] - half / s, cam[..., 2] - half / s], -1).astype(np.float32)


def camera_normalized_to_pixels(cam: np.ndarray, size: float) -> np.ndarray:
    cam = np.asarray(cam, dtype=np.float32)
    half = 0.5 * float(size)
    s = cam[..., 0] * half
    return np.stack([s, cam[..., 1] + half / s, cam[..., 2] + half / s], -1).astype(np.float32)


def make_sample(
    keypoints_2d: np.ndarray,
    keypoints_2d_target: Optional[np.ndarray] = None,
    keypoint_visibility: Optional[np.ndarray] = None,
    joints_3d: Optional[np.ndarray] = None,
    keypoints_3d: Optional[np.ndarray] = None,
    vertices: Optional[np.ndarray] = None,
    camera: Optional[np.ndarray] = None,
    image: Optional[np.ndarray] = None,
    source: int = 0,
    sequence: str = "",
) -> Dict[str, np.ndarray]:
    """Assemble a sample; absent fields are left out and their flag set to 0."""
    kp = np.asarray(keypoints_2d, np.float32)
    k = kp.shape[0]
    s: Dict[str, object] = {"keypoints_2d": kp}
    if keypoints_2d_target is not None:
        s["keypoints_2d_target"] = np.asarray(keypoints_2d_target, np.float32)[:, :2]
        vis = np.ones(k, np.float32) if keypoint_visibility is None else np.asarray(keypoint_visibility, np.float32)
        s["keypoint_visibility"] = vis
    if joints_3d is not None:
        s["joints_3d"] = np.asarray(joints_3d, np.float32)
    if keypoints_3d is not None:
        s["keypoints_3d"] = np.asarray(keypoints_3d, np.float32)
    if vertices is not None:
        s["vertices"] = np.asarray(vertices, np.float32)
    if camera is not None:
        s["camera"] = np.asarray(camera, np.float32)
    if image is not None:
        s["image"] = np.asarray(image, np.float32)
    s["has_image"] = np.float32(image is not None)
    s["has_2d"] = np.float32(keypoints_2d_target is not None)
    s["has_3d"] = np.float32(joints_3d is not None)
    s["has_vertices"] = np.float32(vertices is not None)
    s["has_camera"] = np.float32(camera is not None)
    s["source"] = np.int64(source)
    s["sequence"] = str(sequence)
    return s
