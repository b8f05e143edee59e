"""Linear blend skinning, one pure function per step (smplx ``lbs.py`` order).

Inside ``skin`` arrays are vertex-minor, ``(B, 3, V)``: the blend shapes and the
skinning transforms of a sub-batch are each large matrix products (BLAS stays busy,
as opposed to B small products), and applying the transforms runs over long
contiguous vertex rows.

Bit-for-bit stability: every product is the same BLAS routine on the same operands
as in the plain formulation (numpy's per-matrix dgemm / dgemv for the float64 3x3
kinematics, sgemm for blend shapes and transforms), and every elementwise step keeps
its order of operations; only the data movement around them is arranged for speed.
That matters because generated datasets must not change by a bit when the layer gets
faster: OpenBLAS chooses among kernels by the shape of a call (a one-row product is a
gemv, small products take a direct kernel) and they round differently, so the
products also keep their shapes.
"""
import math
import threading
from typing import List, Optional, Tuple

import numpy as np

from .rotations import axis_angle_to_matrix

BATCH_CHUNK = 64  # bodies per blend-shape product
TRANSFORM_CHUNK = 8  # bodies per transform pass (measured best for 7k-13k vertex models)
_EYE = np.eye(3)


# ---- per-call scratch ---------------------------------------------------------

_SCRATCH = threading.local()


def _scratch(name, shape):
    """A reused float32 work array (one per thread): large temporaries cost page faults every call."""
    size = math.prod(shape)
    buf = getattr(_SCRATCH, name, None)
    if buf is None or buf.size < size:
        buf = np.empty(max(size, 1), np.float32)
        setattr(_SCRATCH, name, buf)
    return buf[:size].reshape(shape)


# ---- pose and shape ---------------------------------------------------------------

def pose_to_rotmats(pose: np.ndarray, num_joints: int) -> np.ndarray:
    """pose: (B, J*3) axis-angle or (B, J, 3, 3). Returns (B, J, 3, 3) float64."""
    if pose.ndim == 4:
        return pose.astype(np.float64, copy=False)
    return axis_angle_to_matrix(pose.reshape(pose.shape[0], num_joints, 3).astype(np.float64))


def blend_coefficients(betas: np.ndarray, rotmats: Optional[np.ndarray] = None) -> np.ndarray:
    """[1, R_j - I for j >= 1 (when rotmats is given), betas] as (B, 1 + 9(J-1) + n) float32.

    betas (B, n); rotmats (B, J, 3, 3) float64 or None (a model without pose correctives).
    The pose-corrective inputs are computed in float64 and rounded once, straight into place.
    """
    B, n = betas.shape
    P = 0 if rotmats is None else 9 * (rotmats.shape[1] - 1)
    coef = np.empty((B, 1 + P + n), np.float32)
    coef[:, 0] = 1.0
    if P:
        np.subtract(rotmats[:, 1:], _EYE, out=coef[:, 1:1 + P].reshape(B, -1, 3, 3))
    coef[:, 1 + P:] = betas
    return coef


def skinning_operands(v_template: np.ndarray, shapedirs: np.ndarray, posedirs: Optional[np.ndarray],
                      weights: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Precompute the two fixed operands of ``skin`` (they never change per call).

    v_template (V,3), shapedirs (V,3,S), posedirs (V,3,P)|None, weights (V,J).
    Returns M (1+P+S, 3V) with columns ordered (coordinate, vertex), so that
    coef @ M lands as (B, 3, V), and Wt (J, V).
    """
    cols = [v_template[:, :, None]]
    if posedirs is not None:
        cols.append(posedirs)
    cols.append(shapedirs)
    full = np.concatenate(cols, axis=2).astype(np.float32)  # (V, 3, K)
    M = np.ascontiguousarray(full.transpose(2, 1, 0).reshape(full.shape[2], -1))
    return M, np.ascontiguousarray(weights.T, dtype=np.float32)


def rest_joints(betas: np.ndarray, joint_template: np.ndarray, joint_shapedirs: np.ndarray) -> np.ndarray:
    """Shaped rest joints without building vertices (J_regressor is linear).

    betas (B, n), joint_template (J, 3) float64, joint_shapedirs (J*3, S) float64 -> (B, J, 3) float64.
    """
    n = betas.shape[1]
    J = joint_template.shape[0]
    return joint_template[None] + (betas.astype(np.float64) @ joint_shapedirs[:, :n].T).reshape(-1, J, 3)


# ---- forward kinematics -----------------------------------------------------------

def kinematic_runs(parents) -> List[Tuple[slice, slice]]:
    """The kinematic tree as runs of joints, parents before children.

    A run is consecutive joint ids of one depth whose parents are consecutive ids or one
    shared joint, so forward kinematics multiplies array views (no gathers, no scatters).
    Returns a list of (joints, parents) index pairs, slices where possible.
    """
    parents = np.asarray(parents)
    depth = np.zeros(len(parents), np.int64)
    for j in range(1, len(parents)):
        depth[j] = depth[parents[j]] + 1
    runs = []
    for d in range(1, int(depth.max()) + 1):
        ids = [int(j) for j in np.nonzero(depth == d)[0]]
        run = [ids[0]]
        for j in ids[1:]:
            if j == run[-1] + 1 and _parent_step(parents, run + [j]) is not None:
                run.append(j)
            else:
                runs.append(_run(parents, run))
                run = [j]
        runs.append(_run(parents, run))
    return runs


def _parent_step(parents, run):
    """0 when the run's joints share one parent, 1 when their parents are consecutive, else None."""
    p = [int(parents[j]) for j in run]
    for step in (0, 1):
        if all(p[i] == p[0] + step * i for i in range(len(p))):
            return step
    return None


def _run(parents, run):
    p0 = int(parents[run[0]])
    step = _parent_step(parents, run)
    par = slice(p0, p0 + 1) if step == 0 else slice(p0, p0 + len(run))
    return slice(run[0], run[-1] + 1), par


class _ChainWork:
    """The arrays of one forward-kinematics call and the views each kinematic run multiplies.

    Taking the views costs more than the products at small batches (a call makes ~60 of them,
    and ``t[:, idx] += ...`` also writes the sum back through ``__setitem__``), so small
    batches keep one of these per (batch, tree) and reuse it; the products and sums are
    the same calls on the same operands either way.
    """

    def __init__(self, B, J, runs, dtype, rot=None):
        self.rot = np.empty((B, J, 3, 3), dtype) if rot is None else rot
        self.rel = np.empty((B, J, 3, 1), dtype)  # (3, 1) vectors: their products stay BLAS gemv calls
        self.R = np.empty((B, J, 3, 3), dtype)
        self.t = np.empty((B, J, 3, 1), dtype)
        R, t, rot, rel = self.R, self.t, self.rot, self.rel
        self.steps = [(R[:, par], rot[:, idx], R[:, idx], rel[:, idx], t[:, idx], t[:, par]) for idx, par in runs]


_CHAIN_CACHE_MAX_BATCH = 16  # at larger batches the per-matrix products dominate and memory would grow


def _chain_work(rotmats, runs, dtype):
    """The work arrays of a call, their rotations holding ``rotmats``."""
    B, J = rotmats.shape[:2]
    if B > _CHAIN_CACHE_MAX_BATCH:
        return _ChainWork(B, J, runs, dtype, rotmats)
    cache = getattr(_SCRATCH, "chains", None)
    if cache is None:
        cache = _SCRATCH.chains = {}
    key = (B, J, id(runs), np.dtype(dtype).char)
    hit = cache.get(key)
    if hit is None or hit[0] is not runs:  # the runs object itself is kept, so its id cannot be reused
        if len(cache) >= 64:
            cache.clear()
        hit = cache[key] = (runs, _ChainWork(B, J, runs, dtype))
    np.copyto(hit[1].rot, rotmats)
    return hit[1]


def forward_kinematics(rotmats: np.ndarray, joints: np.ndarray, parents: np.ndarray, runs: List[Tuple[slice, slice]],
                       transforms: bool = True) -> Tuple[np.ndarray, Optional[np.ndarray]]:
    """Rigid transforms of the kinematic chain.

    rotmats (B, J, 3, 3), joints (B, J, 3) rest joints, parents (J,), runs from
    ``kinematic_runs``. Returns posed joints (B, J, 3) float64 and, when ``transforms``,
    the skinning transforms that map rest-pose points to posed points (rest joint
    location removed) as (B*12, J) float32, rows (body, row, column), ready for ``skin``.
    """
    B, J = rotmats.shape[:2]
    w = _chain_work(rotmats, runs, joints.dtype)
    rel, R, t = w.rel[..., 0], w.R, w.t
    rel[:, 0] = joints[:, 0]
    np.subtract(joints[:, 1:], joints[:, parents[1:]], out=rel[:, 1:])
    R[:, 0] = rotmats[:, 0]
    t[:, 0] = w.rel[:, 0]
    for Rp, rot, Ro, rl, to, tp in w.steps:
        np.matmul(Rp, rot, out=Ro)
        np.matmul(Rp, rl, out=to)
        np.add(to, tp, out=to)
    posed = t[..., 0] if B > _CHAIN_CACHE_MAX_BATCH else t[..., 0].copy()  # cached work is reused next call
    if not transforms:
        return posed, None
    A = np.empty((B, 3, 4, J), np.float32)  # float64 -> float32 once, straight into the stacked layout
    A[:, :, :3] = R.transpose(0, 2, 3, 1)
    np.subtract(t[..., 0], (R @ joints[..., None])[..., 0], out=A[:, :, 3].transpose(0, 2, 1))
    return posed, A.reshape(B * 12, J)


# ---- skinning ---------------------------------------------------------------------

def sum_transform_columns(T: np.ndarray) -> np.ndarray:
    """((R0 x + R1 y) + R2 z) + t per coordinate, in place.

    T (n, 3, 4, V) float32, its rotation columns already multiplied by the rest coordinates.
    Returns the (n, 3, V) view of T's first column that holds the sums: contiguous rows (a
    reduction into the strided output costs 4x more; a sum array of its own, one more pass).
    """
    acc = T[:, :, 0]
    np.add(acc, T[:, :, 1], out=acc)
    acc += T[:, :, 2]
    acc += T[:, :, 3]
    return acc


def skin(M: np.ndarray, Wt: np.ndarray, coef: np.ndarray, A_stacked: np.ndarray, trans: Optional[np.ndarray] = None,
         batch_chunk: int = BATCH_CHUNK, transform_chunk: int = TRANSFORM_CHUNK,
         out: Optional[np.ndarray] = None) -> np.ndarray:
    """Blend shapes + pose correctives + LBS for a batch.

    M (K, 3V), Wt (J, V) from ``skinning_operands``; coef (B, K') uses M's
    leading K' rows; A_stacked (B*12, J); trans (B, 3) float32 or None, added to the
    skinned float32 vertices while they are interleaved (the same rounding as adding
    it afterwards, one pass fewer). Returns (B, V, 3) float32.
    The blend product runs per ``batch_chunk`` bodies, so M (18 MB for SMPL) is read
    once per chunk; the per-vertex transforms (12 x V floats per body) are built and
    applied ``transform_chunk`` bodies at a time so they stay in cache: applying
    them is memory-bound, not compute-bound. Both products keep these shapes whatever
    the batch (cutting them into vertex blocks moved bits for some models).
    ``out``: a (B, V, 3) float32 C-contiguous array to write into and return (a caller posing
    chunk after chunk reuses one: fresh memory of that size costs page faults every call).
    """
    B, K = coef.shape
    V = Wt.shape[1]
    if out is None:
        out = np.empty((B, V, 3), np.float32)
    elif out.shape != (B, V, 3) or out.dtype != np.float32 or not out.flags.c_contiguous:
        raise ValueError(f"out should be a C-contiguous ({B}, {V}, 3) float32 array, found {out.shape} {out.dtype}")
    for s in range(0, B, batch_chunk):
        e = min(s + batch_chunk, B)
        vp = np.matmul(coef[s:e], M[:K], out=_scratch("blend", (e - s, 3 * V))).reshape(e - s, 1, 3, V)
        for s2 in range(s, e, transform_chunk):
            e2 = min(s2 + transform_chunk, e)
            T = np.matmul(A_stacked[12 * s2:12 * e2], Wt, out=_scratch("transforms", (12 * (e2 - s2), V)))
            T = T.reshape(e2 - s2, 3, 4, V)
            T[:, :, :3] *= vp[s2 - s:e2 - s]  # in place: rotation columns times rest coordinates
            acc = sum_transform_columns(T)  # then interleaved by three strided copies
            dst = out[s2:e2]
            for k in range(3):
                if trans is None:
                    dst[:, :, k] = acc[:, k]
                else:
                    np.add(acc[:, k], trans[s2:e2, k:k + 1], out=dst[:, :, k])
    return out
