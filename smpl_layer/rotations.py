"""Rotations: conversions between axis-angle, matrices, quaternions and Euler angles (pure numpy, batched).

The one home of the project's rotation math: the body layer, the shard generator's sources
(procedural, BVH, pose variety) and the tracker all call these, so a sample's bits depend on one
implementation. Quaternions are (w, x, y, z). Axis-angle and matrix conversions keep float32
inputs in float32; the others compute in float64.
"""
from typing import Tuple, Union

import numpy as np

Angle = Union[float, np.ndarray]  # radians: a scalar or an array of any shape

# (x, y, z) @ _CROSS = the row-major cross-product matrix [[0, -z, y], [z, 0, -x], [-y, x, 0]]:
# each entry is one product by +-1 plus exact zeros, so the product is exact whatever its order
_CROSS = np.zeros((3, 9))
_CROSS[0, 5], _CROSS[0, 7], _CROSS[1, 2], _CROSS[1, 6], _CROSS[2, 1], _CROSS[2, 3] = -1, 1, 1, -1, -1, 1
_CONST = {np.dtype(t): (_CROSS.astype(t), np.eye(3, dtype=t)) for t in (np.float32, np.float64)}


def axis_angle_to_matrix(aa) -> np.ndarray:
    """Rodrigues' formula.

    aa: (..., 3) axis-angle vectors. Returns (..., 3, 3).
    Uses a Taylor expansion near zero so tiny angles stay exact to float precision.
    """
    aa = np.asarray(aa)
    dtype = aa.dtype if aa.dtype in (np.float32, np.float64) else np.float64
    aa = aa.astype(dtype, copy=False)
    cross, eye = _CONST[np.dtype(dtype)]
    theta2 = np.add.reduce(aa * aa, axis=-1, keepdims=True)
    theta = np.sqrt(theta2)
    small = theta2 < 1e-8
    # sin(t)/t and (1-cos t)/t^2 with their series near 0 (the selection is skipped
    # when no angle is small: the same values in a third of the calls)
    if small.any():
        safe = np.where(small, 1.0, theta)
        a = np.where(small, 1.0 - theta2 / 6.0, np.sin(safe) / safe)
        b = np.where(small, 0.5 - theta2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    else:
        a = np.sin(theta) / theta
        b = (1.0 - np.cos(theta)) / (theta * theta)
    K = (aa @ cross).reshape(aa.shape[:-1] + (3, 3))
    R = a[..., None] * K
    R += eye  # (the sign of a zero in K cannot reach R: adding the identity turns -0 into +0)
    KK = K @ K
    KK *= b[..., None]
    R += KK
    return R


def matrix_to_axis_angle(R) -> np.ndarray:
    """Inverse of axis_angle_to_matrix, robust at 0 and pi.

    R: (..., 3, 3) rotation matrices. Returns (..., 3), angle in [0, pi].
    """
    R = np.asarray(R, dtype=np.float64)
    shape = R.shape[:-2]
    R = R.reshape(-1, 3, 3)
    tr = np.clip((np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(tr)
    vee = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], -1)
    out = np.empty((R.shape[0], 3))
    sin = np.sin(theta)
    regular = sin > 1e-4
    out[regular] = (theta[regular] / (2.0 * sin[regular]))[:, None] * vee[regular]
    near0 = (~regular) & (theta < np.pi / 2)
    out[near0] = 0.5 * vee[near0]  # theta ~ sin(theta)
    near_pi = (~regular) & ~near0
    if near_pi.any():
        # R ~ 2 n n^T - I: take the largest diagonal column for the axis.
        Rp = R[near_pi]
        B = (Rp + np.eye(3)) / 2.0
        k = np.argmax(np.diagonal(B, axis1=1, axis2=2), axis=1)
        n = B[np.arange(len(k)), :, k] / np.sqrt(np.maximum(B[np.arange(len(k)), k, k], 1e-12))[:, None]
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        # Fix the sign of n with the (small) antisymmetric part.
        sgn = np.sign(np.sum(n * vee[near_pi], axis=1))
        sgn[sgn == 0] = 1.0
        out[near_pi] = (n * sgn[:, None]) * theta[near_pi][:, None]
    return out.reshape(shape + (3,))


def random_rotation(rng: np.random.Generator, n: int) -> np.ndarray:
    """n uniformly distributed rotations (..., 3, 3) from unit quaternions."""
    q = rng.standard_normal((n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return quaternion_to_matrix(q)


def quaternion_to_matrix(q) -> np.ndarray:
    """q: (..., 4) as (w, x, y, z), unit norm. Returns (..., 3, 3)."""
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
    ], axis=-1).reshape(q.shape[:-1] + (3, 3))


def axis_angle_to_quaternion(aa: np.ndarray) -> np.ndarray:
    """(..., 3) axis-angle -> (..., 4) unit quaternions (w, x, y, z)."""
    aa = np.asarray(aa, np.float64)
    angle = np.linalg.norm(aa, axis=-1, keepdims=True)
    # sin(a/2)/a -> 1/2 as a -> 0
    k = np.where(angle > 1e-12, np.sin(0.5 * angle) / np.where(angle > 1e-12, angle, 1.0), 0.5)
    return np.concatenate([np.cos(0.5 * angle), aa * k], axis=-1)


def quat_to_axis_angle(q: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions -> (..., 3) axis-angle with angle in [0, pi].

    Cheaper than going through matrices: the procedural source converts every joint
    of every frame this way.
    """
    q = np.where(q[..., :1] < 0, -q, q)  # w >= 0: the short way round
    v = q[..., 1:]
    n = np.sqrt(np.sum(v * v, axis=-1, keepdims=True))
    angle = 2.0 * np.arctan2(n, q[..., :1])
    scale = np.where(n > 1e-12, angle / np.where(n > 1e-12, n, 1.0), 2.0 / np.maximum(q[..., :1], 1e-12))
    return v * scale


def quat_mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product of (..., 4) quaternions (w, x, y, z)."""
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack([pw * qw - px * qx - py * qy - pz * qz, pw * qx + px * qw + py * qz - pz * qy,
                     pw * qy - px * qz + py * qw + pz * qx, pw * qz + px * qy - py * qx + pz * qw], -1)


def quat_axis(axis: int, angle: Angle) -> np.ndarray:
    """Quaternions (..., 4) of rotations by ``angle`` (...) radians about coordinate axis 0, 1 or 2."""
    h = 0.5 * np.asarray(angle, np.float64)
    q = np.zeros(h.shape + (4,))
    q[..., 0] = np.cos(h)
    q[..., 1 + axis] = np.sin(h)
    return q


def rot_x(a: Angle) -> np.ndarray:
    """Rotations (..., 3, 3) by angles a (...) radians about the x axis."""
    a = np.asarray(a, np.float64)
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([o, z, z, z, c, -s, z, s, c], -1).reshape(a.shape + (3, 3))


def rot_y(a: Angle) -> np.ndarray:
    """Rotations (..., 3, 3) by angles a (...) radians about the y axis."""
    a = np.asarray(a, np.float64)
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([c, z, s, z, o, z, -s, z, c], -1).reshape(a.shape + (3, 3))


def rot_z(a: Angle) -> np.ndarray:
    """Rotations (..., 3, 3) by angles a (...) radians about the z axis."""
    a = np.asarray(a, np.float64)
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([c, -s, z, s, c, z, z, z, o], -1).reshape(a.shape + (3, 3))


def euler_to_matrix(angles: np.ndarray, order: str) -> np.ndarray:
    """R (..., 3, 3) = R_order[0](a_0) R_order[1](a_1) ... for (..., k) radians and a k-letter order ("zyx").

    Composed as quaternions (elementwise products): several times faster than
    multiplying batches of 3 x 3 matrices.
    """
    q = quat_axis("xyz".index(order[0]), angles[..., 0])
    for i in range(1, len(order)):
        q = quat_mul(q, quat_axis("xyz".index(order[i]), angles[..., i]))
    return quaternion_to_matrix(q)


def euler_xyz(angles: np.ndarray) -> np.ndarray:
    """R = Rx(a0) @ Ry(a1) @ Rz(a2) for (..., 3) radians: z applied first, x last.

    Written out entry by entry: ~5x faster than two batched 3x3 products. The same rotation as
    ``euler_to_matrix(angles, "xyz")`` but other bits: the procedural source's collision checks
    (and so its shards) depend on these bits.
    """
    angles = np.asarray(angles, np.float64)
    ca, cb, cc = np.cos(angles[..., 0]), np.cos(angles[..., 1]), np.cos(angles[..., 2])
    sa, sb, sc = np.sin(angles[..., 0]), np.sin(angles[..., 1]), np.sin(angles[..., 2])
    return np.stack([
        cb * cc, -cb * sc, sb,
        sa * sb * cc + ca * sc, ca * cc - sa * sb * sc, -sa * cb,
        sa * sc - ca * sb * cc, ca * sb * sc + sa * cc, ca * cb,
    ], -1).reshape(angles.shape[:-1] + (3, 3))


def euler_xyz_quat(angles: np.ndarray) -> np.ndarray:
    """Quaternion (..., 4) of ``euler_xyz(angles)`` for (..., 3) radians, in closed form (no matrices)."""
    h = 0.5 * np.asarray(angles, np.float64)
    ca, cb, cc = np.cos(h[..., 0]), np.cos(h[..., 1]), np.cos(h[..., 2])
    sa, sb, sc = np.sin(h[..., 0]), np.sin(h[..., 1]), np.sin(h[..., 2])
    return np.stack([ca * cb * cc - sa * sb * sc, sa * cb * cc + ca * sb * sc,
                     ca * sb * cc - sa * cb * sc, ca * cb * sc + sa * sb * cc], -1)


def matrix_to_euler_xyz(rot: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> both xyz Euler solutions (2, ..., 3) radians with R = Rx(a) Ry(b) Rz(c).

    Solution 0 has b in [-pi/2, pi/2]; solution 1 is the same rotation as (a + pi, pi - b, c + pi),
    wrapped to (-pi, pi]. At gimbal lock (cos b = 0) c is set to 0.
    """
    rot = np.asarray(rot, np.float64)
    b = np.arcsin(np.clip(rot[..., 0, 2], -1.0, 1.0))
    a = np.arctan2(-rot[..., 1, 2], rot[..., 2, 2])
    c = np.arctan2(-rot[..., 0, 1], rot[..., 0, 0])
    lock = np.hypot(rot[..., 0, 0], rot[..., 0, 1]) < 1e-9
    if lock.any():  # R = Rx(a) Ry(+-pi/2) Rz(c) depends on a +- c only: put it all in a
        a = np.where(lock, np.arctan2(rot[..., 2, 1], rot[..., 1, 1]), a)
        c = np.where(lock, 0.0, c)
    first = np.stack([a, b, c], -1)
    second = np.stack([a + np.pi, np.pi - b, c + np.pi], -1)
    second = (second + np.pi) % (2 * np.pi) - np.pi
    return np.stack([first, second])


def matrix_to_euler_zyx(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 3) radians (z, y, x) with R = Rz(z) Ry(y) Rx(x); y in [-pi/2, pi/2].

    (scipy's ``as_euler("ZYX")`` agrees to 1e-13 but not bit for bit.)
    """
    R = np.asarray(R, np.float64)
    sy = np.clip(-R[..., 2, 0], -1.0, 1.0)
    y = np.arcsin(sy)
    lock = np.abs(sy) > 1 - 1e-12  # y = +-90 deg: only z -+ x is defined; x = 0
    z = np.where(lock, np.arctan2(-R[..., 0, 1], R[..., 1, 1]), np.arctan2(R[..., 1, 0], R[..., 0, 0]))
    x = np.where(lock, 0.0, np.arctan2(R[..., 2, 1], R[..., 2, 2]))
    return np.stack([z, y, x], -1)


def normalize(v: np.ndarray, eps: float = 1e-6) -> Tuple[np.ndarray, np.ndarray]:
    """(..., 3) -> unit vectors and a (...) mask of those long enough to have a direction."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > eps, n, 1.0), n[..., 0] > eps


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotations (..., 3, 3) taking unit vectors a to unit vectors b (..., 3).

    R = c I + [v]x + v v^T / (1 + c), v = a x b, c = a . b; opposite vectors turn by
    pi about an axis perpendicular to a.
    """
    a, b = np.broadcast_arrays(np.asarray(a, np.float64), np.asarray(b, np.float64))
    v = np.cross(a, b)
    c = np.sum(a * b, axis=-1)
    opposite = c < -1.0 + 1e-9
    k = 1.0 / np.where(opposite, 1.0, 1.0 + c)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    kx, ky, kz = k * x, k * y, k * z
    R = np.stack([c + kx * x, kx * y - z, kx * z + y,
                  kx * y + z, c + ky * y, ky * z - x,
                  kx * z - y, ky * z + x, c + kz * z], -1).reshape(v.shape[:-1] + (3, 3))
    if opposite.any():
        ao = a[opposite]
        e = np.eye(3)[np.argmin(np.abs(ao), axis=-1)]
        n, _ = normalize(np.cross(ao, e))
        R[opposite] = 2.0 * n[..., :, None] * n[..., None, :] - np.eye(3)
    return R


def rotation_about(u: np.ndarray, angle: float) -> np.ndarray:
    """(3, 3) rotation by ``angle`` radians about unit axis u (3,).

    ``axis_angle_to_matrix(angle * u)`` up to the last bits (its products run in another
    order): the BVH retargeting's shards depend on these bits.
    """
    K = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)


def nearest_rotation(H: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> the proper rotations R (det +1) maximising tr(R^T H), by SVD.

    With H the cross-covariance sum_k d_k u_k^T, R minimises sum_k |R u_k - d_k|^2 (Kabsch, Wahba).
    """
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(U @ Vt))
    U[..., :, 2] *= np.where(d == 0, 1.0, d)[..., None]
    return U @ Vt
