"""``load_bvh_smpl``: one BVH file -> SMPL-24 motion in the generator's y-up world."""
import os
from dataclasses import dataclass
from typing import Optional, Union

import numpy as np

from .kinematics import channel_layout
from .reader import Bvh, BvhError, read_bvh
from .retarget import retarget
from .skeletons import SkeletonMap, resolve


@dataclass
class BvhMotion:
    pose: np.ndarray         # (N, 72) float32 axis-angle, root orientation first, y-up world
    trans: np.ndarray        # (N, 3) float32 metres: the SMPL rest pelvis moved onto the rig's
    fps: float               # 1 / Frame Time
    frame_index: np.ndarray  # (N,) int64 the file's own frame numbers (0 = the first line after MOTION)
    skeleton: str            # the skeleton map used
    path: str
    units: float = 1.0       # metres per BVH unit used
    up: str = "y"            # the file's up and facing axes used
    forward: str = "z"


def first_motion_frame(bvh: Bvh) -> int:
    """Index of the first captured frame: after the cgspeed T-pose frame and blank frames, if any.

    The cgspeed CMU conversions put a T-pose before the motion: every root rotation
    exactly 0 and only whole-degree joint rotations (the converter's straightening of
    legs and arms), while the first captured frame after it has fractional degrees. Some
    takes then hold blank frames, every channel exactly 0 (no data yet: the rig's rest
    pose at the origin), which are not motion either. A take whose first frames are
    at rest but as round as the rest of it keeps them.
    """
    rot_cols = np.array([c for _, _, rc, _ in channel_layout(bvh) for c in rc], np.int64)
    blank = np.all(bvh.motion == 0.0, axis=1)
    root_cols = channel_layout(bvh)[0][2]
    first = 0
    if rot_cols.size and bvh.num_frames > 1 and np.all(bvh.motion[0, root_cols] == 0.0):
        v = bvh.motion[:, rot_cols]
        whole = np.all(v == np.round(v), axis=1)
        captured = np.nonzero(~blank[1:])[0]
        if whole[0] and captured.size and not whole[1 + captured[0]]:
            first = 1
    while first < bvh.num_frames and blank[first]:
        first += 1
    if first == bvh.num_frames:
        raise BvhError(f"{bvh.path}: line {bvh.motion_line}: no motion: every frame is blank or the T-pose")
    return first


def load_bvh_smpl(path: Union[str, os.PathLike], skeleton: Union[str, SkeletonMap] = "auto",
                  rest: Optional[np.ndarray] = None) -> BvhMotion:
    """Read a BVH file and retarget it to SMPL-24 (axis-angle) in the y-up world.

    skeleton: "auto" (detect a built-in map from the joint names), "cmu-mb",
    "cmu-3dsmax", "cmu-daz", a YAML skeleton map path, or a ``SkeletonMap``.
    rest: (24, 3) SMPL rest joints to retarget onto (default: the open body's).
    The cgspeed T-pose frame 0 and blank frames after it are dropped when present
    (``frame_index`` then starts at 1 or later). Raises ``BvhError`` (a ``synth.motion.amass.BadSequence``)
    naming the file and line.
    """
    bvh = read_bvh(path)
    smap = resolve(skeleton, bvh.path, bvh.names)
    first = first_motion_frame(bvh)
    rows = np.arange(first, bvh.num_frames)
    r = retarget(bvh, smap, rows, rest)
    return BvhMotion(r.pose.astype(np.float32), r.trans.astype(np.float32), float(bvh.fps), rows.astype(np.int64),
                     smap.name, str(path), r.units, r.up, r.forward)
