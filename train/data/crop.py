"""The square crop around a person: from a box, and image pixels <-> normalised crop coordinates.

One rule for every reader of real data (COCO annotations, detector results,
OpenPose, the field's preprocessed npz files) and for ``xformer predict``, so a
person is framed the same way in training, evaluation and inference:

* a box ``(x, y, w, h)`` in image pixels gives a square crop centred on the
  box with side ``box_scale * max(w, h)`` (``box_scale`` 1.25 by default: the
  crop the MoCap shards are rendered with holds the keypoints' box in its
  middle 80 %, i.e. 1.25 x that box);
* the field's npz files store the crop directly as ``center`` and
  ``scale = side / 200``;
* a crop pixel ``u`` (continuous, docs/conventions.md) and the image pixel
  ``U`` are related by ``U = x0 + u * side / S`` with ``x0 = cx - side / 2``; in
  normalised coordinates ``x_n = 2 (U - x0) / side - 1`` whatever the crop's
  resolution ``S``.

All functions take arrays with any leading shape; a crop is three arrays
``cx, cy, side`` of the same leading shape as one point set.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

__all__ = ["BOX_SCALE", "SquareCrop", "crop_from_box", "crop_from_center_scale", "box_from_keypoints"]

BOX_SCALE = 1.25  # crop side / longer box side (COCO source, predict)
SPIN_SCALE_UNIT = 200.0  # the field's npz files: scale = crop side / 200 px


@dataclass
class SquareCrop:
    """Square crops in image pixels: centres ``cx, cy`` and sides ``side``, each (N,) (or scalars)."""

    cx: np.ndarray
    cy: np.ndarray
    side: np.ndarray

    def __post_init__(self):
        self.cx, self.cy, self.side = (np.asarray(a, np.float64) for a in (self.cx, self.cy, self.side))

    def __getitem__(self, i) -> "SquareCrop":
        return SquareCrop(self.cx[i], self.cy[i], self.side[i])

    def to_normalized(self, uv: np.ndarray) -> np.ndarray:
        """Image pixels (..., K, 2) -> normalised crop coordinates in [-1, 1] (float64)."""
        uv = np.asarray(uv, np.float64)
        x0 = (self.cx - self.side / 2)[..., None]
        y0 = (self.cy - self.side / 2)[..., None]
        s = self.side[..., None]
        return np.stack([2 * (uv[..., 0] - x0) / s - 1, 2 * (uv[..., 1] - y0) / s - 1], -1)

    def to_pixels(self, xy: np.ndarray) -> np.ndarray:
        """Normalised crop coordinates (..., K, 2) -> image pixels (float64)."""
        xy = np.asarray(xy, np.float64)
        half = (self.side / 2)[..., None]
        return np.stack([self.cx[..., None] + xy[..., 0] * half, self.cy[..., None] + xy[..., 1] * half], -1)

    def camera_to_pixels(self, camera: np.ndarray) -> np.ndarray:
        """Weak perspective (s, tx, ty) of normalised crop coordinates -> the same in image pixels.

        U = cx + side/2 * s (X + tx) = S (X + tx + cx / S) with S = s side / 2 (same for y).
        """
        cam = np.asarray(camera, np.float64)
        s_img = cam[..., 0] * self.side / 2
        return np.stack([s_img, cam[..., 1] + self.cx / s_img, cam[..., 2] + self.cy / s_img], -1)

    @property
    def top_left(self):
        return self.cx - self.side / 2, self.cy - self.side / 2


def crop_from_box(box_xywh, box_scale: float = BOX_SCALE) -> SquareCrop:
    """Boxes (..., 4) ``x, y, w, h`` in image pixels -> the square crop around each."""
    b = np.asarray(box_xywh, np.float64)
    side = np.maximum(b[..., 2], b[..., 3]) * float(box_scale)
    return SquareCrop(b[..., 0] + b[..., 2] / 2, b[..., 1] + b[..., 3] / 2, side)


def crop_from_center_scale(center, scale) -> SquareCrop:
    """The field's npz layout: ``center`` (..., 2) px and ``scale`` (...,) = side / 200."""
    c = np.asarray(center, np.float64)
    return SquareCrop(c[..., 0], c[..., 1], np.asarray(scale, np.float64) * SPIN_SCALE_UNIT)


def box_from_keypoints(keypoints: np.ndarray, visible: np.ndarray) -> np.ndarray:
    """(N, K, 2) pixels and (N, K) bool -> (N, 4) xywh tight boxes of the visible keypoints.

    A person with no visible keypoint gets a NaN box (callers skip those).
    """
    kp = np.asarray(keypoints, np.float64)
    vis = np.asarray(visible, bool)
    big = np.where(vis[..., None], kp, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows: persons without keypoints
        lo, hi = np.nanmin(big, axis=-2), np.nanmax(big, axis=-2)
    return np.concatenate([lo, hi - lo], -1)
