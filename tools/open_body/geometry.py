"""Numpy geometry helpers: rotations, winding numbers, T-pose checks, body measures."""
from __future__ import annotations

import numpy as np


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(..., 3, 3) smallest rotation taking unit-normalised a onto b."""
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    v = np.cross(a, b)
    c = np.sum(a * b, axis=-1)[..., None, None]
    vx = skew(v)
    eye = np.broadcast_to(np.eye(3), vx.shape)
    # Rodrigues with sin/(1+cos) folded in; a and b are never opposite here.
    return eye + vx + vx @ vx / (1.0 + c)


def skew(v: np.ndarray) -> np.ndarray:
    z = np.zeros(v.shape[:-1])
    return np.stack(
        [
            np.stack([z, -v[..., 2], v[..., 1]], -1),
            np.stack([v[..., 2], z, -v[..., 0]], -1),
            np.stack([-v[..., 1], v[..., 0], z], -1),
        ],
        -2,
    )


def winding_numbers(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Generalised winding number of each point w.r.t. a closed triangle mesh.

    ~1 inside, ~0 outside (sum of Van Oosterom-Strackee solid angles / 4 pi).
    """
    tri = vertices[faces].astype(np.float64)  # (F, 3, 3)
    out = np.empty(len(points))
    for i, p in enumerate(np.asarray(points, dtype=np.float64)):
        a, b, c = (tri[:, k] - p for k in range(3))
        la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
        det = np.einsum("ij,ij->i", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("ij,ij->i", a, b) * lc
               + np.einsum("ij,ij->i", b, c) * la + np.einsum("ij,ij->i", c, a) * lb)
        out[i] = np.arctan2(det, den).sum() / (2.0 * np.pi)
    return out


def segment_elevations_deg(joints: np.ndarray, chain: tuple[int, int, int]) -> np.ndarray:
    """Angles (deg) above horizontal of the two segments a->b, b->c (y-up)."""
    a, b, c = (joints[..., i, :] for i in chain)
    out = []
    for p, q in ((a, b), (b, c)):
        d = q - p
        out.append(np.degrees(np.arcsin(d[..., 1] / np.linalg.norm(d, axis=-1))))
    return np.stack(out, axis=-1)


def segment_deviation_deg(joints: np.ndarray, chain: tuple[int, int, int], axis: np.ndarray) -> np.ndarray:
    """Angles (deg) between the segments a->b, b->c and a fixed direction."""
    a, b, c = (joints[..., i, :] for i in chain)
    out = []
    for p, q in ((a, b), (b, c)):
        d = q - p
        cos = d @ axis / np.linalg.norm(d, axis=-1)
        out.append(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
    return np.stack(out, axis=-1)


def heights(vertices: np.ndarray) -> np.ndarray:
    """(B,) extent along y (the SMPL up axis) of (B, V, 3) vertices."""
    return vertices[..., 1].max(-1) - vertices[..., 1].min(-1)


def volumes(vertices: np.ndarray, faces: np.ndarray, chunk: int = 50) -> np.ndarray:
    """(B,) enclosed volumes (m^3) of (B, V, 3) closed meshes (chunked: bounded memory)."""
    out = []
    for i in range(0, len(vertices), chunk):
        a, b, c = (vertices[i : i + chunk, faces[:, k]] for k in range(3))
        out.append(np.abs(np.einsum("bfi,bfi->b", a, np.cross(b, c)) / 6.0))
    return np.concatenate(out)


BODY_DENSITY = 980.0  # kg/m^3, as anny's Anthropometry


def body_measures(vertices: np.ndarray, faces: np.ndarray) -> dict:
    """Height (m), mass (kg, volume x 980 kg/m^3) and BMI of (B, V, 3) rest meshes."""
    h = heights(vertices)
    mass = volumes(vertices, faces) * BODY_DENSITY
    return {"height_m": h, "mass_kg": mass, "bmi": mass / h**2}
