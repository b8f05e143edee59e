"""Frame helpers of the retargeting: signed angles about an axis, triads, Wahba fits, axis conjugation
(pure numpy, float64); the generic rotations are ``smpl_layer.rotations``."""
import numpy as np

from smpl_layer.rotations import nearest_rotation, normalize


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
    return nearest_rotation(np.einsum("nki,kj->nij", d, u))


def conjugate(M: np.ndarray, G: np.ndarray) -> np.ndarray:
    """M G M^T (N, 3, 3) for (N, 3, 3) rotations G and a signed axis permutation M (3, 3) (a gather, no products)."""
    perm = np.argmax(np.abs(M), axis=1)
    sign = M[np.arange(3), perm]
    return G[:, perm][:, :, perm] * (sign[:, None] * sign[None, :])
