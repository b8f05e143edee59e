"""Fitting helpers (numpy/scipy): PCA shape space, NNLS vertex regressors, weights."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import nnls


@dataclass
class ShapeSpace:
    mean: np.ndarray  # (V, 3)
    dirs: np.ndarray  # (V, 3, K), each column scaled by its std: betas ~ N(0, 1)
    std: np.ndarray  # (K,)
    explained: np.ndarray  # (K,) cumulative fraction of variance explained

    def coefficients(self, meshes: np.ndarray) -> np.ndarray:
        """(N, K) betas of meshes (N, V, 3) by orthogonal projection."""
        X = (meshes - self.mean).reshape(len(meshes), -1)
        unit = self.dirs.reshape(-1, self.dirs.shape[-1]) / self.std
        return X @ unit / self.std

    def reconstruct(self, betas: np.ndarray) -> np.ndarray:
        return self.mean + np.einsum("vck,nk->nvc", self.dirs, betas)


def pca_shape_space(meshes: np.ndarray, num_components: int) -> ShapeSpace:
    """PCA of (N, V, 3) meshes through the N x N Gram matrix (N << 3V)."""
    N = len(meshes)
    mean = meshes.mean(0)
    X = (meshes - mean).reshape(N, -1)
    vals, U = np.linalg.eigh(X @ X.T)
    order = np.argsort(vals)[::-1]
    vals, U = np.clip(vals[order], 0.0, None), U[:, order]
    k = num_components
    unit = X.T @ U[:, :k] / np.sqrt(vals[:k])  # (3V, k) orthonormal
    std = np.sqrt(vals[:k] / (N - 1))
    dirs = (unit * std).reshape(mean.shape + (k,))
    explained = np.cumsum(vals[:k]) / vals.sum()
    return ShapeSpace(mean=mean, dirs=dirs, std=std, explained=explained)


def orient_components(space: ShapeSpace, meshes: np.ndarray, first_sign_reference: np.ndarray) -> ShapeSpace:
    """Fix each direction's sign deterministically.

    Direction 0 is signed so that its betas correlate positively with
    ``first_sign_reference`` (the draws' heights); the others so that their
    largest-magnitude entry is positive.
    """
    dirs = space.dirs.copy()
    flat = dirs.reshape(-1, dirs.shape[-1])
    for k in range(flat.shape[1]):
        if k == 0:
            c = space.coefficients(meshes)[:, 0]
            sign = np.sign(np.corrcoef(c, first_sign_reference)[0, 1])
        else:
            sign = np.sign(flat[np.argmax(np.abs(flat[:, k])), k])
        flat[:, k] *= sign if sign != 0 else 1.0
    return ShapeSpace(space.mean, flat.reshape(dirs.shape), space.std, space.explained)


def candidate_vertices(mean_mesh: np.ndarray, point: np.ndarray, factor: float = 2.0,
                       margin: float = 0.02) -> np.ndarray:
    """Vertices within max(factor * d, d + margin) of point, d its nearest-vertex distance."""
    dist = np.linalg.norm(mean_mesh - point, axis=1)
    d = dist.min()
    return np.flatnonzero(dist <= max(factor * d, d + margin))


def fit_point_regressor(meshes: np.ndarray, targets: np.ndarray, candidates: np.ndarray,
                        sum_weight: float = 100.0) -> np.ndarray:
    """Non-negative weights w over ``candidates`` with sum 1 and w @ mesh ~ target.

    meshes (N, V, 3), targets (N, 3). Solved with NNLS on the stacked
    coordinates plus a heavily weighted sum-to-one row, then renormalised.
    """
    A = meshes[:, candidates, :].transpose(0, 2, 1).reshape(-1, len(candidates))
    b = targets.reshape(-1)
    A = np.vstack([A, np.full((1, len(candidates)), sum_weight)])
    b = np.concatenate([b, [sum_weight]])
    w, _ = nnls(A, b, maxiter=50 * A.shape[1])
    return w / w.sum()


def regression_errors(R: np.ndarray, meshes: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """(N, P) distances between regressed points and targets."""
    return np.linalg.norm(np.einsum("pv,nvc->npc", R, meshes) - targets, axis=-1)


def aggregate_weights(bone_weights: np.ndarray, owners: np.ndarray, num_joints: int) -> np.ndarray:
    """(V, J) joint weights: each bone's weight summed into its owning joint, rows normalised."""
    onehot = np.zeros((len(owners), num_joints))
    onehot[np.arange(len(owners)), owners] = 1.0
    W = bone_weights @ onehot
    return W / W.sum(1, keepdims=True)


def sparsify_rows(R: np.ndarray, threshold: float) -> np.ndarray:
    """Zero entries below threshold and renormalise each row to sum 1."""
    S = np.where(R >= threshold, R, 0.0)
    return S / S.sum(1, keepdims=True)
