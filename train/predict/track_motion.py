"""A track's predictions as one motion in a y-up world: pose, shape and pelvis position per frame.

**World frame.** The predictions' camera frame is OpenCV's (x right, y down, z
forward); the motion's world is the body model's y-up frame seen from the camera:
``W = Rx(180 deg) C`` (x right, y up, z towards the camera), so a person facing the
camera faces +z, as the body model's rest pose does. The root orientation turns with
it (``R_w = Rx(180 deg) R_cam``); the other joints' rotations are local and stay.

**Translation.** Predictions are root-centred with a weak-perspective camera per
person per frame, ``U = S (X + TX)`` in image pixels (``SquareCrop.camera_to_pixels``):
the pelvis projects to ``S TX``, and ``S`` is pixels per metre at the person's depth.
With a pinhole of nominal focal length ``f`` (pixels) and principal point ``(cx, cy)``
that depth is ``Z = f / S`` and the pelvis sits at
``((S TX - cx) / S, (S TY - cy) / S, f / S)`` in the camera frame. ``f`` is a stated
constant (``TrackConfig.focal_px``); the principal point is the centre of the box that
holds every box of the sequence (the images' size is not in the keypoint files).
Depth is only as good as the scale: it moves by ``f / S^2`` per pixel of scale.

**Gaps.** A track missing for some frames (the tracker bridges up to its ``max_gap``)
is filled in: rotations by normalised linear interpolation of sign-continuous
quaternions, betas and pelvis linearly; ``observed`` says which frames were predicted.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import List, Optional

import numpy as np

from smpl_layer.rotations import (
    axis_angle_to_matrix,
    axis_angle_to_quaternion,
    matrix_to_axis_angle,
    quat_to_axis_angle,
)
from synth.geometry import CANONICAL
from train.data.crop import BOX_SCALE, crop_from_box
from train.predict.smoothing import OneEuroConfig, continuous_quaternions, smooth_track

__all__ = ["TrackConfig", "TrackMotion", "pelvis_in_camera", "principal_point", "camera_to_world",
           "fill_gaps", "track_motions"]


@dataclass
class TrackConfig:
    fps: float = 30.0
    focal_px: float = 1000.0                # nominal focal length of the video's camera, pixels
    box_scale: float = BOX_SCALE            # the crops the predictions' cameras refer to
    smooth: Optional[OneEuroConfig] = None  # None: the parameters as predicted


@dataclass
class TrackMotion:
    name: str                 # file label of the track
    frames: np.ndarray        # (T,) int64 the sequence's frame numbers, consecutive
    observed: np.ndarray      # (T,) bool: predicted (not filled in)
    rows: np.ndarray          # (T,) int64 row of the predictions per frame, -1 where filled in
    pose: np.ndarray          # (T, 72) float64 axis-angle, root orientation in the y-up world
    betas: np.ndarray         # (T, B) float64
    pelvis: np.ndarray        # (T, 3) float64 metres, y-up world
    fps: float

    @property
    def shape(self) -> np.ndarray:
        """(B,) the track's one body shape: the mean of its predicted frames' betas."""
        return self.betas[self.observed].mean(axis=0)


def principal_point(bbox: np.ndarray) -> np.ndarray:
    """(N, 4) xywh boxes of a sequence -> (2,) centre of the box around all of them."""
    lo = bbox[:, :2].min(0)
    hi = (bbox[:, :2] + bbox[:, 2:]).max(0)
    return 0.5 * (lo + hi)


def pelvis_in_camera(camera_px: np.ndarray, focal_px: float, principal: np.ndarray) -> np.ndarray:
    """(N, 3) image-pixel weak-perspective cameras (S, TX, TY) -> (N, 3) pelvis positions, metres, camera frame."""
    cam = np.asarray(camera_px, np.float64)
    S = cam[:, 0]
    xy = (S[:, None] * cam[:, 1:] - np.asarray(principal, np.float64)) / S[:, None]
    return np.concatenate([xy, (focal_px / S)[:, None]], axis=1)


def camera_to_world(root_aa: np.ndarray, pelvis_cam: np.ndarray):
    """(N, 3) camera-frame root axis-angle, (N, 3) pelvis -> the y-up world's (root axis-angle, pelvis)."""
    R = CANONICAL @ axis_angle_to_matrix(np.asarray(root_aa, np.float64))
    return matrix_to_axis_angle(R), np.asarray(pelvis_cam, np.float64) @ CANONICAL.T


def fill_gaps(frames: np.ndarray, pose: np.ndarray, betas: np.ndarray, pelvis: np.ndarray):
    """Observed frames (n,) increasing, (n, 72), (n, B), (n, 3) -> every frame from the first to the last.

    Returns (frames (T,), observed (T,) bool, index (T,) into the observed arrays or -1,
    pose (T, 72), betas (T, B), pelvis (T, 3)), float64.
    """
    frames = np.asarray(frames, np.int64)
    full = np.arange(frames[0], frames[-1] + 1)
    observed = np.isin(full, frames)
    index = np.full(len(full), -1, np.int64)
    index[observed] = np.arange(len(frames))
    q = continuous_quaternions(axis_angle_to_quaternion(np.asarray(pose, np.float64).reshape(len(frames), -1, 3)))

    def interp(a):
        flat = a.reshape(len(frames), -1)
        return np.stack([np.interp(full, frames, flat[:, c]) for c in range(flat.shape[1])], 1).reshape(
            (len(full),) + a.shape[1:])

    qf = interp(q)
    qf /= np.linalg.norm(qf, axis=-1, keepdims=True)
    return (full, observed, index, quat_to_axis_angle(qf).reshape(len(full), -1),
            interp(np.asarray(betas, np.float64)), interp(np.asarray(pelvis, np.float64)))


def track_motions(preds, frame: np.ndarray, track: np.ndarray, labels: List[str],
                  cfg: TrackConfig = TrackConfig()) -> List[TrackMotion]:
    """One TrackMotion per track, in track order.

    preds: :class:`train.predict.persons.Predictions` with ``pose`` and ``betas``; frame (N,) and
    track (N,) int64 per prediction row; labels: a file label per track id.
    """
    if len(track) == 0:
        return []
    cams = crop_from_box(preds.bbox, cfg.box_scale).camera_to_pixels(preds.camera)
    pelvis_cam = pelvis_in_camera(cams, cfg.focal_px, principal_point(np.asarray(preds.bbox, np.float64)))
    root, pelvis = camera_to_world(np.asarray(preds.pose, np.float64)[:, :3], pelvis_cam)
    pose = np.asarray(preds.pose, np.float64).copy()
    pose[:, :3] = root
    out = []
    for t in np.unique(track):
        rows = np.flatnonzero(track == t)
        rows = rows[np.argsort(frame[rows], kind="stable")]
        full, observed, index, p, b, c = fill_gaps(frame[rows], pose[rows], preds.betas[rows], pelvis[rows])
        if cfg.smooth is not None:
            p, b, c = smooth_track(p, b, c, cfg.fps, cfg.smooth)
        rows_full = np.where(index >= 0, rows[np.maximum(index, 0)], -1)
        out.append(TrackMotion(labels[int(t)], full, observed, rows_full, p, b, c, float(cfg.fps)))
    return out
