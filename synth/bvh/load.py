"""``load_bvh_smpl``: one BVH file -> SMPL-24 motion in the generator's y-up world."""
from dataclasses import dataclass

import numpy as np

from .kinematics import channel_layout
from .reader import read_bvh
from .retarget import retarget
from .skeletons import resolve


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


def added_tpose_frame(bvh):
    """Whether frame 0 is the T-pose the cgspeed CMU conversions put before the motion.

    That frame has every root rotation exactly 0 and only whole-degree joint rotations
    (the converter's straightening of the legs and arms), and the next frame is a
    captured one (fractional degrees). A file whose motion starts at rest does not
    match: its frame 1 is as round as frame 0.
    """
    if bvh.num_frames < 2:
        return False
    rot_cols = np.array([c for _, _, rc, _ in channel_layout(bvh) for c in rc], np.int64)
    if rot_cols.size == 0:
        return False
    root_cols = channel_layout(bvh)[0][2]

    def whole(row):
        v = bvh.motion[row, rot_cols]
        return bool(np.all(v == np.round(v)))

    return bool(np.all(bvh.motion[0, root_cols] == 0.0)) and whole(0) and not whole(1)


def load_bvh_smpl(path, skeleton="auto", rest=None):
    """Read a BVH file and retarget it to SMPL-24 (axis-angle) in the y-up world.

    skeleton: "auto" (detect a built-in map from the joint names), "cmu-mb",
    "cmu-3dsmax", "cmu-daz", a YAML skeleton map path, or a ``SkeletonMap``.
    rest: (24, 3) SMPL rest joints to retarget onto (default: the open body's).
    The cgspeed T-pose frame 0 is dropped when present (``frame_index`` then starts
    at 1). Raises ``BvhError`` (a ``synth.amass.BadSequence``) naming the file and line.
    """
    bvh = read_bvh(path)
    smap = resolve(skeleton, bvh.path, bvh.names)
    first = 1 if added_tpose_frame(bvh) else 0
    rows = np.arange(first, bvh.num_frames)
    r = retarget(bvh, smap, rows, rest)
    return BvhMotion(r.pose.astype(np.float32), r.trans.astype(np.float32), float(bvh.fps), rows.astype(np.int64),
                     smap.name, str(path), r.units, r.up, r.forward)
