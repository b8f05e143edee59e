"""Forward kinematics of a parsed BVH file, vectorised over frames.

Local transform of joint j: translation t_j (its OFFSET, with the components its
position channels give replaced by them) and rotation R_j = R_1 R_2 R_3, the Euler
rotations of its rotation channels composed in the listed order (intrinsic).
Global: G_j = G_parent T(t_j) R_j. Everything stays in the file's axes and units.
"""
from typing import List, Optional, Sequence, Tuple

import numpy as np

from smpl_layer.rotations import euler_to_matrix

from .reader import Bvh

#: per joint: (position columns, position axes, rotation columns, rotation order)
ChannelLayout = List[Tuple[List[int], List[int], List[int], str]]


def channel_layout(bvh: Bvh) -> ChannelLayout:
    """Per joint: (position columns, position axes, rotation columns, rotation order) of ``bvh.motion``."""
    out = []
    for (start, _), chans in zip(bvh.columns(), bvh.channels):
        pc, pa, rc, order = [], [], [], ""
        for k, c in enumerate(chans):
            axis = c[0].lower()
            if c[1:].lower() == "position":
                pc.append(start + k)
                pa.append("xyz".index(axis))
            else:
                rc.append(start + k)
                order += axis
        out.append((pc, pa, rc, order))
    return out


def local_transforms(bvh: Bvh, rows: Optional[np.ndarray] = None) -> Tuple[np.ndarray, np.ndarray]:
    """Local translations (J, N, 3) and rotations (J, N, 3, 3) of frames ``rows`` (default all).

    Joint-major, so that each joint's (N, 3, 3) block is contiguous for the chain products.
    """
    motion = bvh.motion if rows is None else bvh.motion[rows]
    N, J = motion.shape[0], len(bvh.names)
    trans = np.broadcast_to(bvh.offsets[:, None], (J, N, 3)).copy()
    rot = np.broadcast_to(np.eye(3), (J, N, 3, 3)).copy()
    by_order = {}
    for j, (pc, pa, rc, order) in enumerate(channel_layout(bvh)):
        if pc:
            trans[j][:, pa] = motion[:, pc]
        if rc:
            by_order.setdefault(order, []).append((j, rc))
    for order, items in by_order.items():  # one batched Euler conversion per distinct channel order
        joints = [j for j, _ in items]
        cols = np.array([rc for _, rc in items]).T  # (k, len(order))
        rot[joints] = euler_to_matrix(np.radians(motion.T[cols].transpose(1, 2, 0)), order)
    return trans, rot


def forward_kinematics(bvh: Bvh, rows: Optional[np.ndarray] = None) -> Tuple[np.ndarray, np.ndarray]:
    """Global joint positions (N, J, 3) and rotations (N, J, 3, 3), file axes and units."""
    pos, glob = chain(bvh.parents, *local_transforms(bvh, rows))
    return pos.transpose(1, 0, 2), glob.transpose(1, 0, 2, 3)


def chain(parents: Sequence[int], trans: np.ndarray, rot: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Compose joint-major local transforms (J, N, 3), (J, N, 3, 3) down the hierarchy.

    parents (J,), parents before children. Returns joint-major global positions (J, N, 3)
    and rotations (J, N, 3, 3).
    """
    pos, glob = np.empty_like(trans), np.empty_like(rot)
    for j, p in enumerate(parents):
        if p < 0:
            pos[j], glob[j] = trans[j], rot[j]
        else:
            pos[j] = pos[p] + np.einsum("nab,nb->na", glob[p], trans[j])
            np.matmul(glob[p], rot[j], out=glob[j])
    return pos, glob


def rest_translations(bvh: Bvh) -> np.ndarray:
    """(J, 3) local translations of the rig's rest (zero-rotation) pose.

    A joint's OFFSET, except where position channels move a non-root joint: the
    bone then is whatever those channels hold, so their median over the frames
    (constant for a rigid skeleton) replaces the OFFSET components they name.
    """
    t = bvh.offsets.copy()
    for j, (pc, pa, _, _) in enumerate(channel_layout(bvh)):
        if pc and bvh.parents[j] >= 0:
            t[j, pa] = np.median(bvh.motion[:, pc], axis=0)
    return t


def rest_positions(bvh: Bvh) -> np.ndarray:
    """(J, 3) joint positions of the rest pose, the root at its OFFSET."""
    t = rest_translations(bvh)
    pos = np.zeros_like(t)
    for j, p in enumerate(bvh.parents):
        pos[j] = t[j] + (pos[p] if p >= 0 else 0.0)
    return pos


def end_site_positions(bvh: Bvh, pos: np.ndarray, glob: np.ndarray) -> np.ndarray:
    """Posed End Site positions (E, N, 3) from joint-major (J, N, 3) and (J, N, 3, 3)."""
    p = bvh.end_parents
    return pos[p] + np.einsum("enab,eb->ena", glob[p], bvh.end_offsets)
