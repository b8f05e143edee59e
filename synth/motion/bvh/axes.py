"""A BVH file's world axes and units: given by the skeleton map or measured from the rig."""
from typing import Dict, Optional, Tuple

import numpy as np

from smpl_layer import SMPL_JOINTS
from smpl_layer.rotations import normalize

from .reader import Bvh, BvhError
from .skeletons import CMU_UNIT

# common units (metres per unit) a measured rig size is snapped to when it is within SNAP of one
KNOWN_UNITS = (1.0, 0.3048, CMU_UNIT, 0.0254, 0.01, 0.001)
SNAP = 1.3
SIZE_CHAINS = (("pelvis", "spine1", "spine2", "spine3", "neck", "head"), ("L_hip", "L_knee", "L_ankle"))


def axis_vector(axis: str) -> np.ndarray:
    """"y" / "-z" ... -> unit vector (3,)."""
    v = np.zeros(3)
    v["xyz".index(axis[-1])] = -1.0 if axis.startswith("-") else 1.0
    return v


def snap_axis(v: np.ndarray, exclude: Optional[str] = None) -> str:
    """The signed coordinate axis nearest to vector v (3,), optionally not along ``exclude``."""
    v = np.asarray(v, np.float64).copy()
    if exclude is not None:
        v["xyz".index(exclude[-1])] = 0.0
    k = int(np.argmax(np.abs(v)))
    return ("-" if v[k] < 0 else "") + "xyz"[k]


def world_basis(up: str, forward: str) -> np.ndarray:
    """M (3, 3) taking the file's world axes to the y-up world: up -> +y, forward -> +z (a proper rotation)."""
    u, f = axis_vector(up), axis_vector(forward)
    return np.stack([np.cross(u, f), u, f])


def detect_axes(path: str, pos: np.ndarray, mapped: Dict[int, int], up: Optional[str] = None) -> Tuple[str, str]:
    """(up, forward) world axes of a file from its motion: pelvis to neck, and the hips' left-right line.

    pos (J, N, 3) posed rig joints (joint-major); mapped {SMPL index: rig index};
    ``up`` when known. Medians over the frames: a clip that is mostly upright decides.
    """
    if up is None:
        top = next((mapped[s] for s in (12, 15, 9, 6, 3) if s in mapped), None)
        if top is None:
            raise BvhError(f"{path}: cannot detect the up axis without a mapped neck, head or spine joint; "
                           f"give up: in a skeleton map")
        up = snap_axis(np.median(normalize(pos[top] - pos[mapped[0]])[0], axis=0))
    sides = next(((mapped[a], mapped[b]) for a, b in ((1, 2), (16, 17), (13, 14)) if a in mapped and b in mapped),
                 None)
    if sides is None:
        raise BvhError(f"{path}: cannot detect the facing direction without mapped left and right hips or "
                       f"shoulders; give forward: in a skeleton map")
    facing = np.cross(pos[sides[0]] - pos[sides[1]], axis_vector(up))  # SMPL: left x up = forward
    return up, snap_axis(np.median(facing, axis=0), exclude=up)


def _path_length(parents, bone, a, b):
    """Bone length along the rig's hierarchy from joint a down to its descendant b."""
    total = 0.0
    while b != a and b >= 0:
        total += bone[b]
        b = parents[b]
    return total


def metres_per_unit(bvh: Bvh, joint_map: Dict[str, str], rest: np.ndarray, rest_trans: np.ndarray) -> float:
    """Units from the rig's size: its spine and leg bone lengths against the SMPL rest skeleton's.

    rest (24, 3) SMPL rest joints (metres), rest_trans (J, 3) the rig's rest bones.
    Snapped to a common unit (m, ft, CMU's, inch, cm, mm) within 30% of the estimate,
    so an ordinary human's rig keeps its exact units; a pose does not change it.
    """
    idx = {n: i for i, n in enumerate(bvh.names)}
    bone = np.linalg.norm(rest_trans, axis=1)
    rig = smpl = 0.0
    for names in SIZE_CHAINS:
        have = [s for s in names if s in joint_map]
        for a, b in zip(have, have[1:]):
            rig += _path_length(bvh.parents, bone, idx[joint_map[a]], idx[joint_map[b]])
            smpl += np.linalg.norm(rest[SMPL_JOINTS.index(b)] - rest[SMPL_JOINTS.index(a)])
    if not (rig > 0 and smpl > 0):
        raise BvhError(f"{bvh.path}: units: auto needs two mapped joints of the spine or of the left leg to "
                       f"measure the rig; give units: in the skeleton map")
    est = smpl / rig
    near = min(KNOWN_UNITS, key=lambda u: abs(np.log(u / est)))
    return near if abs(np.log(near / est)) < np.log(SNAP) else float(est)
