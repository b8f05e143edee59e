"""Temporal smoothing of a track's body parameters: the One-Euro filter (Casiez et al., CHI 2012).

A first-order low-pass filter whose cutoff rises with the signal's speed,
``cutoff = min_cutoff + beta * |dx/dt|`` (the speed itself low-passed at ``d_cutoff``):
slow motion is smoothed hard (jitter goes), fast motion passes with little lag.

Rotations are filtered as unit quaternions, each made continuous in sign with the
previous frame's (q and -q are one rotation; a flip would read as a jump), and
normalised back to rotations afterwards. Betas and translations are filtered as they
are. The filter runs causally, frame after frame, as it would on a live stream.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from smpl_layer.rotations import axis_angle_to_quaternion, quat_to_axis_angle

__all__ = ["OneEuroConfig", "one_euro", "continuous_quaternions", "smooth_rotations", "smooth_track"]


@dataclass
class OneEuroConfig:
    min_cutoff: float = 0.5   # Hz: the cutoff at rest (lower: smoother, more lag when slow)
    beta: float = 4.0         # s per unit: how fast the cutoff rises with speed (higher: less lag when fast)
    d_cutoff: float = 1.0     # Hz: the cutoff of the speed estimate


def _alpha(cutoff, fps: float):
    tau = 1.0 / (2.0 * np.pi * cutoff)
    return 1.0 / (1.0 + tau * fps)


def one_euro(x: np.ndarray, fps: float, cfg: OneEuroConfig = OneEuroConfig()) -> np.ndarray:
    """(T, ...) samples at ``fps`` -> (T, ...) filtered float64, every channel independently."""
    if not (fps > 0 and cfg.min_cutoff > 0 and cfg.beta >= 0 and cfg.d_cutoff > 0):
        raise ValueError(f"one-euro: fps, min_cutoff and d_cutoff must be > 0 and beta >= 0, got fps {fps}, {cfg}")
    x = np.asarray(x, np.float64)
    out = np.empty_like(x)
    if len(x) == 0:
        return out
    out[0] = x[0]
    dx = np.zeros_like(x[0])
    a_d = _alpha(cfg.d_cutoff, fps)
    for t in range(1, len(x)):
        dx = dx + a_d * ((x[t] - out[t - 1]) * fps - dx)
        a = _alpha(cfg.min_cutoff + cfg.beta * np.abs(dx), fps)
        out[t] = out[t - 1] + a * (x[t] - out[t - 1])
    return out


def continuous_quaternions(q: np.ndarray) -> np.ndarray:
    """(T, ..., 4) -> the same rotations with each frame's sign the one nearest the previous frame's."""
    q = np.array(q, np.float64)
    for t in range(1, len(q)):
        flip = np.sum(q[t] * q[t - 1], axis=-1) < 0
        q[t][flip] *= -1.0
    return q


def smooth_rotations(aa: np.ndarray, fps: float, cfg: OneEuroConfig = OneEuroConfig()) -> np.ndarray:
    """(T, J, 3) axis-angle -> (T, J, 3) filtered axis-angle (quaternions filtered, then normalised)."""
    q = one_euro(continuous_quaternions(axis_angle_to_quaternion(aa)), fps, cfg)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return quat_to_axis_angle(q)


def smooth_track(pose: np.ndarray, betas: np.ndarray, trans: np.ndarray, fps: float,
                 cfg: OneEuroConfig = OneEuroConfig()):
    """(T, 72) axis-angle, (T, B), (T, 3) -> the three filtered, float64."""
    T = len(pose)
    rot = smooth_rotations(np.asarray(pose, np.float64).reshape(T, -1, 3), fps, cfg).reshape(T, -1)
    return rot, one_euro(betas, fps, cfg), one_euro(trans, fps, cfg)
