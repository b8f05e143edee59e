"""Batched rotation helpers for retargeting (pure numpy, float64)."""
from typing import Tuple

import numpy as np

EPS = 1e-6


def normalize(v: np.ndarray, eps: float = EPS) -> Tuple[np.ndarray, np.ndarray]:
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
    """(3, 3) rotation by ``angle`` radians about unit axis u (3,)."""
    K = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)


def angle_about(u: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Signed angle (radians) turning a to b about unit axis u, both projected onto the plane normal to u.

    u, a, b (3,)."""
    a = a - np.dot(a, u) * u
    b = b - np.dot(b, u) * u
    return float(np.arctan2(np.dot(u, np.cross(a, b)), np.dot(a, b)))


def triad(u1: np.ndarray, u2: np.ndarray, d1: np.ndarray, d2: np.ndarray) -> np.ndarray:
    """Rotations (N, 3, 3) taking u1 exactly to d1 and u2 as near to d2 as that allows.

    u1, u2 (3,) rest vectors; d1, d2 (N, 3) posed ones (need not be unit or orthogonal).
    """
    def frame(a, b):
        a = normalize(a)[0]
        c = normalize(np.cross(a, b))[0]
        return np.stack([a, np.cross(c, a), c], axis=-1)  # orthonormal columns
    return frame(d1, d2) @ np.swapaxes(frame(u1, u2), -1, -2)


def wahba(u: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Rotations (N, 3, 3) minimising sum_k |R u_k - d_k|^2; u (K, 3), d (N, K, 3) (SVD solution)."""
    B = np.einsum("nki,kj->nij", d, u)
    U, _, Vt = np.linalg.svd(B)
    s = np.sign(np.linalg.det(U @ Vt))
    U[:, :, 2] *= np.where(s == 0, 1.0, s)[:, None]
    return U @ Vt


def conjugate(M: np.ndarray, G: np.ndarray) -> np.ndarray:
    """M G M^T (N, 3, 3) for (N, 3, 3) rotations G and a signed axis permutation M (3, 3) (a gather, no products)."""
    perm = np.argmax(np.abs(M), axis=1)
    sign = M[np.arange(3), perm]
    return G[:, perm][:, :, perm] * (sign[:, None] * sign[None, :])
