"""A reference SMPL skeleton for plausibility checks: forward kinematics and capsule collisions.

The rest joints approximate the SMPL neutral template (metres, y up, facing +z,
left at +x), rounded; they only serve to reject self-intersecting procedural
poses, so a few millimetres do not matter. The body's volume is modelled by
capsules around bones with conservative radii.
"""
from typing import Optional

import numpy as np

from smpl_layer import SMPL_PARENTS
from smpl_layer.rotations import euler_xyz, quat_axis, quat_mul, rot_x, rot_y, rot_z

PARENTS = np.array(SMPL_PARENTS)
REST_JOINTS = np.array([
    [0.000, -0.230, 0.025], [0.060, -0.320, 0.015], [-0.060, -0.320, 0.015], [0.000, -0.115, 0.000],
    [0.105, -0.700, 0.012], [-0.105, -0.700, 0.012], [0.000, 0.020, 0.028], [0.087, -1.105, -0.033],
    [-0.087, -1.105, -0.033], [0.000, 0.075, 0.031], [0.118, -1.162, 0.094], [-0.118, -1.162, 0.094],
    [0.000, 0.293, -0.004], [0.076, 0.200, -0.008], [-0.076, 0.200, -0.008], [0.000, 0.360, 0.050],
    [0.174, 0.231, -0.018], [-0.174, 0.231, -0.018], [0.432, 0.211, -0.042], [-0.432, 0.211, -0.042],
    [0.681, 0.222, -0.045], [-0.681, 0.222, -0.045], [0.763, 0.215, -0.057], [-0.763, 0.215, -0.057],
])

# name -> (joint a, joint b, radius); the head capsule extends above the head joint.
CAPSULES = {
    "torso_low": (0, 6, 0.10), "torso_up": (6, 12, 0.11), "head": (15, 24, 0.09),
    "l_uarm": (16, 18, 0.045), "l_farm": (18, 20, 0.04), "l_hand": (20, 22, 0.04),
    "r_uarm": (17, 19, 0.045), "r_farm": (19, 21, 0.04), "r_hand": (21, 23, 0.04),
    "l_thigh": (1, 4, 0.065), "l_shin": (4, 7, 0.05), "l_foot": (7, 10, 0.04),
    "r_thigh": (2, 5, 0.065), "r_shin": (5, 8, 0.05), "r_foot": (8, 11, 0.04),
}
_PAIRS = []
for s, o in (("l", "r"), ("r", "l")):
    for a in (f"{s}_farm", f"{s}_hand"):
        _PAIRS += [(a, "torso_low"), (a, "torso_up"), (a, "head"), (a, f"{o}_farm"), (a, f"{o}_hand"),
                   (a, f"{s}_thigh"), (a, f"{o}_thigh"), (a, f"{s}_shin"), (a, f"{o}_shin")]
    _PAIRS += [(f"{s}_uarm", f"{o}_uarm"), (f"{s}_uarm", "head")]
    for a in (f"{s}_shin", f"{s}_foot"):
        _PAIRS += [(a, f"{o}_thigh"), (a, f"{o}_shin"), (a, f"{o}_foot"), (a, "torso_low")]
PAIRS = sorted({tuple(sorted(p)) for p in _PAIRS})
CONTACT = 0.8  # capsules may touch (skin compresses): flag only below 80% of the radii sum


_REST25 = np.vstack([REST_JOINTS, REST_JOINTS[15] + [0.0, 0.16, 0.0]])
_PARENTS25 = np.append(PARENTS, 15)
_OFFSETS = _REST25[1:] - _REST25[_PARENTS25[1:]]


def forward_kinematics(local_rot: np.ndarray) -> np.ndarray:
    """local_rot (T, 24, 3, 3) -> posed joints (T, 25, 3), root at the origin; 24 = top of head.

    Global rotations are kept as separate contiguous (T, 3, 3) arrays: gathering them
    from one (T, 25, 3, 3) array costs more than the products themselves.
    """
    T = local_rot.shape[0]
    G = [np.ascontiguousarray(local_rot[:, 0])]
    p = np.zeros((T, 25, 3))
    for j in range(1, 25):
        par = _PARENTS25[j]
        G.append(G[par] @ np.ascontiguousarray(local_rot[:, j]) if j < 24 else G[par])
        p[:, j] = p[:, par] + G[par] @ _OFFSETS[j - 1]
    return p


_HAS_CHILD = np.isin(np.arange(24), _PARENTS25[1:])


def rotation_planes(quats: np.ndarray) -> np.ndarray:
    """(T, 24, 4) unit quaternions (w, x, y, z) -> their rotation matrices as planes (3, 3, 24, T)."""
    w, x, y, z = np.moveaxis(quats, -1, 0).transpose(0, 2, 1)  # each (24, T)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    R = np.empty((3, 3) + w.shape)
    R[0, 0], R[0, 1], R[0, 2] = 1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy)
    R[1, 0], R[1, 1], R[1, 2] = 2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx)
    R[2, 0], R[2, 1], R[2, 2] = 2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy)
    return R


def joint_planes(rot_planes: np.ndarray) -> np.ndarray:
    """``forward_kinematics`` on planes: local rotations (3, 3, 24, T) -> posed joints (3, T, 25).

    Each step is a flat elementwise pass over all frames instead of one small BLAS product per
    frame and joint (~5x faster); the values agree with ``forward_kinematics`` to rounding
    (~1e-15 m), not bit for bit.
    """
    T = rot_planes.shape[-1]
    G = [rot_planes[:, :, 0]]
    p = np.empty((3, T, 25))
    p[:, :, 0] = 0.0
    for j in range(1, 25):
        par = _PARENTS25[j]
        Gp, off = G[par], _OFFSETS[j - 1]
        p[:, :, j] = p[:, :, par] + Gp[:, 0] * off[0] + Gp[:, 1] * off[1] + Gp[:, 2] * off[2]
        if j < 24:
            L = rot_planes[:, :, j]
            G.append(Gp[:, 0:1] * L[0] + Gp[:, 1:2] * L[1] + Gp[:, 2:3] * L[2] if _HAS_CHILD[j] else None)
    return p


def segment_distance(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Closest distance between segments [p1, q1] and [p2, q2]; (..., 3) arrays -> (...).

    Ericson, Real-Time Collision Detection, 5.1.9 (no degenerate segments here: bones
    have length). Written on coordinate planes: every step is a flat elementwise pass.
    """
    return _segment_distance_planes(*(np.moveaxis(np.asarray(x, np.float64), -1, 0) for x in (p1, q1, p2, q2)))


def _segment_distance_planes(P1, Q1, P2, Q2, with_den=False):
    """segment_distance on (3, ...) coordinate planes; with_den, also |d1|^2 |d2|^2 - (d1.d2)^2,
    which is small for near-parallel segments."""
    d1, d2, r = Q1 - P1, Q2 - P2, P1 - P2

    def dot(u, v):
        return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]

    a, e, f, c, b = dot(d1, d1), dot(d2, d2), dot(d2, r), dot(d1, r), dot(d1, d2)
    den = a * e - b * b
    ok = den > 1e-12
    s = np.where(ok, np.clip((b * f - c * e) / np.where(ok, den, 1.0), 0.0, 1.0), 0.0)
    t = (b * s + f) / e
    t_c = np.clip(t, 0.0, 1.0)
    s = np.where(t != t_c, np.clip((b * t_c - c) / a, 0.0, 1.0), s)
    diff = r + d1 * s - d2 * t_c
    d = np.sqrt(dot(diff, diff))
    return (d, den) if with_den else d


_IDX = np.array([[CAPSULES[a][0], CAPSULES[a][1], CAPSULES[b][0], CAPSULES[b][1]] for a, b in PAIRS])
_MIN_DIST = np.array([CONTACT * (CAPSULES[a][2] + CAPSULES[b][2]) for a, b in PAIRS])
_CAPSULE_ENDS = np.array([CAPSULES[c][:2] for c in CAPSULES]).T  # (2, C) joint ids
_PAIR_CAPSULES = np.array([[list(CAPSULES).index(c) for c in pair] for pair in PAIRS]).T  # (2, P)
# Pairs are culled on a bound, then measured exactly: the margin keeps rounding in the bound
# (~1e-16 m) from culling a pair whose exact distance could fall under its threshold.
_CULL_MARGIN = 1e-9


def collisions(joints: np.ndarray) -> np.ndarray:
    """(T, 25, 3) posed joints -> (T,) bool: some pair of capsules interpenetrates.

    Points of a segment lie within half its length of its midpoint, so two segments are at
    least |m1 - m2| - h1 - h2 apart; only pairs that bound does not clear (~13% of them for
    procedural motion) get the exact distance, which decides as if every pair had.
    """
    planes = np.ascontiguousarray(np.moveaxis(joints, -1, 0))  # (3, T, 25)
    t, p = _near_pairs(planes)
    bad = np.zeros(len(joints), bool)
    if len(t):
        d = _segment_distance_planes(*(planes[:, t, _IDX[p, i]] for i in range(4)))
        bad[t[d < _MIN_DIST[p]]] = True
    return bad


def _near_pairs(planes):
    """(frame, pair) indices of the pairs the midpoint bound does not clear; planes (3, T, 25)."""
    a, b = planes[:, :, _CAPSULE_ENDS[0]], planes[:, :, _CAPSULE_ENDS[1]]  # (3, T, C)
    mid = (a + b) * 0.5
    bone = b - a
    half = np.sqrt(bone[0] * bone[0] + bone[1] * bone[1] + bone[2] * bone[2]) * 0.5  # (T, C)
    gap = mid[:, :, _PAIR_CAPSULES[0]] - mid[:, :, _PAIR_CAPSULES[1]]  # (3, T, P)
    reach = half[:, _PAIR_CAPSULES[0]] + half[:, _PAIR_CAPSULES[1]] + (_MIN_DIST + _CULL_MARGIN)
    return np.nonzero(gap[0] * gap[0] + gap[1] * gap[1] + gap[2] * gap[2] < reach * reach)


# A pair measured on ``joint_planes`` decides on its own when its distance clears the threshold
# by this much (the two kinematics differ by ~1e-15 m) and the bones are not near parallel,
# where the segment distance switches formulas; other frames take the exact path.
_DECIDE_MARGIN = 1e-9
_NEAR_PARALLEL = 1e-9  # |d1|^2 |d2|^2 sin^2 of the bones' angle; the formula switches at 1e-12


def intersecting(euler_deg: np.ndarray, quats: np.ndarray) -> np.ndarray:
    """(T,) bool: ``collisions(forward_kinematics(local_rotations(euler_deg)))``, the same answer
    for every frame, computed mostly on planes.

    euler_deg (T, 24, 3) local angles, root row 0; quats (T, 24, 4) their quaternions
    (``smpl_layer.rotations.euler_xyz_quat`` of the radians), which a caller converting poses has anyway.
    A frame with a pair within ``_DECIDE_MARGIN`` of its threshold, or with near-parallel
    bones, is decided by the exact path.
    """
    planes = joint_planes(rotation_planes(quats))
    t, p = _near_pairs(planes)
    bad = np.zeros(len(euler_deg), bool)
    if len(t):
        d, den = _segment_distance_planes(*(planes[:, t, _IDX[p, i]] for i in range(4)), with_den=True)
        bad[t[d < _MIN_DIST[p]]] = True
        unsure = np.unique(t[(np.abs(d - _MIN_DIST[p]) < _DECIDE_MARGIN) | (den < _NEAR_PARALLEL)])
        if len(unsure):
            bad[unsure] = collisions(forward_kinematics(local_rotations(euler_deg[unsure])))
    return bad


def local_rotations(euler_deg: np.ndarray, root_deg: Optional[np.ndarray] = None) -> np.ndarray:
    """(T, 24, 3) local xyz Euler angles in degrees (and (T, 3) root) -> (T, 24, 3, 3)."""
    rot = euler_xyz(np.radians(euler_deg))
    if root_deg is not None:
        rot[:, 0] = root_matrix(root_deg)
    return rot


def root_matrix(root_deg: np.ndarray) -> np.ndarray:
    """Root orientation (T, 3, 3) Ry(heading) @ Rx(tilt) @ Rz(lean) from (T, 3) = (tilt, heading, lean) degrees.

    Heading first (leftmost) so that it is exactly the twist the generator's
    canonicalisation removes.
    """
    r = np.radians(root_deg)
    return rot_y(r[:, 1]) @ rot_x(r[:, 0]) @ rot_z(r[:, 2])


def root_quat(root_deg: np.ndarray) -> np.ndarray:
    """Quaternion (T, 4) (w, x, y, z) of ``root_matrix``."""
    r = np.radians(root_deg)
    return quat_mul(quat_mul(quat_axis(1, r[:, 1]), quat_axis(0, r[:, 0])), quat_axis(2, r[:, 2]))
