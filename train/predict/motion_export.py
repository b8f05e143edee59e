"""A track's motion (:class:`train.predict.track_motion.TrackMotion`) written as motion files that mocap tools read.

* **AMASS** ``<track>_poses.npz`` (the SMPL+H release's layout and names): ``poses``
  (T, 156) axis-angle, root 0:3 and body 3:66 as predicted, SMPL's hand joints (22, 23)
  on SMPL-H's first index-finger joints (22 and 37, columns 66:69 and 111:114, where
  the AMASS reader takes them back from), the other finger joints zero; ``betas`` (10,)
  the track's one shape; ``trans`` (T, 3) metres with the pelvis at ``J0(betas) + trans``;
  ``mocap_framerate``; ``gender`` "neutral". AMASS is **z-up**: the y-up world is turned
  by ``Z_UP_TO_Y_UP^T`` (y-up (x, y, z) -> z-up (x, -z, y)), root orientation and pelvis
  together. Beside them, ``frame`` (T,) (the sequence's frame numbers) and ``observed``
  (T,) (False where a gap was filled in), which AMASS readers ignore.
* **BVH** ``<track>.bvh``: the body model's skeleton for the track's shape (its rest
  joints, centimetres, SMPL joint names), y up, facing +z; the root ``pelvis`` with 6
  channels (``Xposition Yposition Zposition Zrotation Yrotation Xrotation``), every other
  joint 3 (``Zrotation Yrotation Xrotation``), degrees, ``R = Rz Ry Rx`` (intrinsic);
  End Sites continue the leaves (head up, feet forward, hands along the forearm).
  ``synth.motion.bvh`` reads it back with its ``smpl`` skeleton map (found by ``auto``).

Files are written atomically.
"""
from __future__ import annotations

import io
from pathlib import Path
from typing import Callable

import numpy as np

from smpl_layer.keypoints import SMPL_JOINTS, SMPL_PARENTS
from smpl_layer.rotations import axis_angle_to_matrix, matrix_to_axis_angle, matrix_to_euler_zyx
from synth.atomic_io import write_atomic
from synth.geometry import Z_UP_TO_Y_UP

__all__ = ["amass_arrays", "write_amass", "bvh_text", "write_bvh",
           "SMPLH_LEFT_INDEX1", "SMPLH_RIGHT_INDEX1", "BVH_UNITS"]

SMPLH_LEFT_INDEX1, SMPLH_RIGHT_INDEX1 = 22, 37  # SMPL-H joints standing for SMPL's hands
BVH_UNITS = 0.01                                  # metres per BVH unit (centimetres)
LEAF_SITE_M = 0.1                                 # length of the End Sites after the leaves
_Y_TO_Z = Z_UP_TO_Y_UP.T


def amass_arrays(motion, rest_pelvis: Callable[[np.ndarray], np.ndarray]) -> dict:
    """The npz's arrays for a TrackMotion; rest_pelvis(betas (B,)) -> J0 (3,) of the body model."""
    T = len(motion.frames)
    shape = motion.shape
    poses = np.zeros((T, 156), np.float64)
    poses[:, :66] = motion.pose[:, :66]
    poses[:, 3 * SMPLH_LEFT_INDEX1:3 * SMPLH_LEFT_INDEX1 + 3] = motion.pose[:, 66:69]
    poses[:, 3 * SMPLH_RIGHT_INDEX1:3 * SMPLH_RIGHT_INDEX1 + 3] = motion.pose[:, 69:72]
    poses[:, :3] = matrix_to_axis_angle(_Y_TO_Z @ axis_angle_to_matrix(motion.pose[:, :3]))
    trans = motion.pelvis @ _Y_TO_Z.T - np.asarray(rest_pelvis(shape), np.float64)
    return {"poses": poses, "betas": shape.astype(np.float64), "trans": trans,
            "mocap_framerate": np.float64(motion.fps), "gender": np.array("neutral"),
            "frame": motion.frames.astype(np.int64), "observed": motion.observed.astype(bool)}


def write_amass(path, motion, rest_pelvis) -> Path:
    buf = io.BytesIO()
    np.savez(buf, **amass_arrays(motion, rest_pelvis))
    return write_atomic(path, buf.getvalue())


def _children(j):
    return [c for c in range(len(SMPL_PARENTS)) if SMPL_PARENTS[c] == j]


def _leaf_site(j, rest):
    name = SMPL_JOINTS[j]
    if name == "head":
        d = np.array([0.0, 1.0, 0.0])
    elif name.endswith("_foot"):
        d = np.array([0.0, 0.0, 1.0])
    else:  # hands: the forearm continued
        d = rest[j] - rest[SMPL_PARENTS[j]]
        d = d / np.linalg.norm(d)
    return LEAF_SITE_M * d


def bvh_text(motion, rest_joints: np.ndarray) -> str:
    """The BVH file of a TrackMotion; rest_joints (24, 3) metres: the body's rest joints for its shape."""
    rest = np.asarray(rest_joints, np.float64)
    order, lines = [], ["HIERARCHY"]

    def fmt(v):
        return " ".join(f"{x:.6f}" for x in v)

    def joint(j, depth):
        pad = "  " * depth
        order.append(j)
        if j == 0:
            lines.append(f"ROOT {SMPL_JOINTS[j]}")
            offset = rest[0]
            channels = "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"
        else:
            lines.append(f"{pad}JOINT {SMPL_JOINTS[j]}")
            offset = rest[j] - rest[SMPL_PARENTS[j]]
            channels = "CHANNELS 3 Zrotation Yrotation Xrotation"
        lines.extend([f"{pad}{{", f"{pad}  OFFSET {fmt(offset / BVH_UNITS)}", f"{pad}  {channels}"])
        kids = _children(j)
        for c in kids:
            joint(c, depth + 1)
        if not kids:
            lines.extend([f"{pad}  End Site", f"{pad}  {{",
                          f"{pad}    OFFSET {fmt(_leaf_site(j, rest) / BVH_UNITS)}", f"{pad}  }}"])
        lines.append(f"{pad}}}")

    joint(0, 0)
    T = len(motion.frames)
    euler = np.degrees(matrix_to_euler_zyx(axis_angle_to_matrix(motion.pose.reshape(T, 24, 3))))
    values = np.concatenate([motion.pelvis[:, None] / BVH_UNITS, euler[:, order]], axis=1).reshape(T, -1)
    lines += ["MOTION", f"Frames: {T}", f"Frame Time: {1.0 / motion.fps:.8f}"]
    lines += [" ".join(f"{x:.6f}" for x in row) for row in values]
    return "\n".join(lines) + "\n"


def write_bvh(path, motion, rest_joints: np.ndarray) -> Path:
    return write_atomic(path, bvh_text(motion, rest_joints))
