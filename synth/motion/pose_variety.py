"""Pose variety around real clips: mirrored frames, perturbed frames, random poses within joint limits.

All in SMPL-24 axis-angle, y-up world, left at +x (docs/conventions.md). Joint limits and
the capsule self-intersection check are the procedural source's (``synth.motion.procedural.limits``,
``synth.motion.procedural.skeleton``): local xyz Euler angles, R = Rx(x) Ry(y) Rz(z). Every random
number is a function of (seed, sequence, frame), so any frame is reproducible on its own.
"""
from typing import Sequence

import numpy as np

from smpl_layer.keypoints import SMPL24_FLIP
from smpl_layer.rotations import (
    axis_angle_to_matrix,
    euler_xyz,
    euler_xyz_quat,
    matrix_to_euler_xyz,
    quat_to_axis_angle,
)

from .. import rng as R
from .procedural import limits, skeleton

_MIRROR_AXIS_ANGLE = np.array([1.0, -1.0, -1.0])   # M R M with M = diag(-1, 1, 1): (x, y, z) -> (x, -y, -z)
_MIRROR_POINT = np.array([-1.0, 1.0, 1.0])
_LO, _HI = np.radians(limits.LIMITS_LO), np.radians(limits.LIMITS_HI)
_TAG_RANDOM, _TAG_PERTURB = 0x7A2D, 0x9E27
RANDOM_ROUNDS = 32   # candidates per random pose before it falls back to the rest pose


def mirror_pose(pose: np.ndarray) -> np.ndarray:
    """(n, 72) axis-angle -> the left/right mirror image's pose (n, 72).

    Mirroring through the sagittal plane x = 0 conjugates every rotation by M = diag(-1, 1, 1),
    which maps an axis-angle (x, y, z) to (x, -y, -z), and swaps left and right joints.
    """
    p = np.asarray(pose).reshape(-1, 24, 3)
    return (p[:, SMPL24_FLIP] * _MIRROR_AXIS_ANGLE).reshape(-1, 72).astype(np.asarray(pose).dtype)


def mirror_trans(trans: np.ndarray) -> np.ndarray:
    """(n, 3) root translation of the mirror image (x -> -x; exact for a pelvis on the midline)."""
    return (np.asarray(trans) * _MIRROR_POINT).astype(np.asarray(trans).dtype)


def _outside(e):
    """How far (..., 24, 3) angles lie outside the joint limits, summed over a joint's axes (..., 24)."""
    return np.sum(np.maximum(_LO - e, 0.0) + np.maximum(e - _HI, 0.0), axis=-1)


def local_euler(pose: np.ndarray) -> np.ndarray:
    """(n, 72) axis-angle -> (n, 24, 3) local xyz Euler angles, radians, of the solution nearer the limits.

    The root row is the root orientation's first solution (it has no limits).
    """
    both = matrix_to_euler_xyz(axis_angle_to_matrix(np.asarray(pose, np.float64).reshape(-1, 24, 3)))
    second = _outside(both[1]) < _outside(both[0]) - 1e-12
    second[:, 0] = False
    return np.where(second[..., None], both[1], both[0])


def euler_to_pose(euler: np.ndarray) -> np.ndarray:
    """(n, 24, 3) local xyz Euler radians -> (n, 72) float32 axis-angle."""
    return quat_to_axis_angle(euler_xyz_quat(euler)).reshape(len(euler), 72).astype(np.float32)


def collides(euler: np.ndarray) -> np.ndarray:
    """(n,) bool: the body (root upright) self-intersects on the reference capsule skeleton.

    euler (n, 24, 3) local xyz Euler radians (the root row is ignored)."""
    rot = euler_xyz(euler)
    rot[:, 0] = np.eye(3)
    return skeleton.collisions(skeleton.forward_kinematics(rot))


def frame_keys(seed: int, tag: int, sequence: int, frames: Sequence[int]) -> np.ndarray:
    """(n,) counter-based keys of frames ``frames`` of sequence ``sequence`` for one use ``tag``."""
    base = int(R.sample_key(int(seed), np.array([(int(tag) << 32) + int(sequence)]))[0])
    return R.sample_key(base, np.asarray(frames, np.int64))


def random_poses(seed: int, sequence: int, frames: Sequence[int]) -> np.ndarray:
    """Frames (n,) of random-pose sequence ``sequence`` -> (n, 72) float32 poses.

    Each joint is uniform within its limits; a frame draws candidates until one passes the
    capsule check (at most ``RANDOM_ROUNDS``, then the rest pose, which passes). The root
    is upright (its translation is the caller's: zero).
    """
    keys = frame_keys(seed, _TAG_RANDOM, sequence, frames)
    out = np.zeros((len(keys), 24, 3))
    todo = np.arange(len(keys))
    for r in range(RANDOM_ROUNDS):
        if not len(todo):
            break
        u = R.uniform(keys[todo], r * 72, 72).reshape(-1, 24, 3)
        e = _LO + (_HI - _LO) * u
        e[:, 0] = 0.0
        ok = ~collides(e)
        out[todo[ok]] = e[ok]
        todo = todo[~ok]
    return euler_to_pose(out)


def perturbation(seed: int, sequence: int, deg: float) -> np.ndarray:
    """Smooth perturbation parameters of one sequence: (3, 2, 24, 3) amplitude (rad), frequency (Hz), phase.

    Two sinusoids per joint axis with amplitudes N(0, (deg / sqrt 2)^2), as the procedural source's.
    """
    g = np.random.default_rng(np.random.SeedSequence([int(seed), _TAG_PERTURB, int(sequence)]))
    amp = g.normal(0.0, np.radians(deg) / np.sqrt(2.0), (2, 24, 3))
    freq = g.uniform(0.1, 0.8, (2, 24, 3))
    phase = g.uniform(0.0, 2 * np.pi, (2, 24, 3))
    amp[:, 0] = 0.0
    return np.stack([amp, freq, phase])


def perturb(pose: np.ndarray, t: np.ndarray, params: np.ndarray) -> np.ndarray:
    """Perturb real frames: (n, 72) pose, (n,) times in seconds, ``perturbation`` params -> (n, 72) float32.

    Angles move by the smooth perturbation and are clipped to the joint limits widened to
    include the real angle (a real pose beyond a conservative limit is kept, never pushed
    further out). A frame whose perturbed pose self-intersects keeps its real pose.
    """
    e = local_euler(pose)
    amp, freq, phase = params
    delta = np.sum(amp * np.sin(2 * np.pi * freq * np.asarray(t, np.float64)[:, None, None, None] + phase), axis=1)
    lo, hi = np.minimum(_LO, e), np.maximum(_HI, e)
    p = np.clip(e + delta, lo, hi)
    p[:, 0] = e[:, 0]
    out = euler_to_pose(p)
    bad = collides(p)
    out[bad] = np.asarray(pose, np.float32)[bad]
    return out
