"""Mesh hierarchy full -> ~1/4 -> ~1/16 vertices, built from a mesh's own faces.

METRO-lineage models predict a coarse mesh (431 of SMPL's 6890 vertices) and
up-sample it (431 -> 1723 -> 6890).  The public matrices only exist for SMPL, so
this module builds an equivalent hierarchy for any triangle mesh (SMPL, the open
body model, a test icosphere):

* **Down-sampling is vertex selection**: level ``l+1`` keeps ``ceil(n_l / factor)``
  vertices of level ``l``, picked by farthest-point sampling (deterministic,
  starting at vertex 0).  Ground-truth coarse meshes are therefore plain index
  selections of the full mesh (``MeshHierarchy.downsample``).
* **Up-sampling is sparse and affine**: every vertex of level ``l`` is a weighted
  sum of ``k`` nearby vertices of level ``l+1`` (neighbours in the geodesic
  Voronoi graph of the kept vertices, so weights never mix e.g. an arm and the
  torso).  Weights sum to one per row, which makes up-sampling translation
  equivariant; the model still applies it root-relative (see
  ``train.model.heads.MeshUpsampler``) so that user-supplied, non-affine
  matrices behave too.  Weights are convex (non-negative, fitted on the
  template by non-negative least squares with a small ridge towards
  inverse-distance weights), so they never extrapolate wildly on posed meshes.
* **Body parts** (``skin_weights`` given, e.g. the body model's skinning weights,
  and optionally ``posed`` meshes of the body): candidates are the coarse vertices
  nearest in position *and* skinning weights (``HierarchyConfig.skin_scale`` metres
  per unit of weight distance), and the combination matches the fine vertex's
  position on the template and in every posed mesh, and its skinning weights
  (``skin_fit``); weights may go down to ``min_weight`` (affine within a part).
  The levels are fitted from the coarsest down, each on the coarser level as the
  up-sampling delivers it.  Fitted on the template alone, a hand vertex mixed coarse
  vertices of the thigh it rests beside and followed them once the arm moved.

The result depends only on (faces, template vertices, build parameters); its
:func:`hierarchy_key` is a SHA-256 of those inputs.  This module only computes and
converts arrays (the network gets tensors, never files): ``train.tasks.hierarchy_cache``
keeps built hierarchies on disk under that key.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from typing import Dict, List, Optional, Tuple

import numpy as np
import scipy.sparse as sp
from scipy.optimize import nnls
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

__all__ = [
    "HierarchyConfig",
    "MeshHierarchy",
    "check_mesh",
    "check_posed",
    "check_skin_weights",
    "compute_mesh_hierarchy",
    "hierarchy_key",
    "body_hierarchy_config",
]

_ALGORITHM_VERSION = 1  # the skinning-weight build has its own key inputs (weights, skin_*)


@dataclass(frozen=True)
class HierarchyConfig:
    """Parameters of the hierarchy (all part of the cache key)."""

    #: level l+1 keeps ceil(n_l / factors[l]) vertices: (4, 4) gives 6890 -> 1723 -> 431
    #: (SMPL) and 13348 -> 3337 -> 835 (open body); (4, 8) gives 13348 -> 3337 -> 418.
    factors: Tuple[int, ...] = (4, 4)
    #: explicit vertex counts of the coarser levels (e.g. (1723, 431), the paper's SMPL
    #: hierarchy, on any mesh); when given, ``factors`` is ignored
    counts: Tuple[int, ...] = ()
    num_neighbors: int = 4     # non-zeros per row of each up-sampling matrix
    num_candidates: int = 8    # coarse vertices a row's non-zeros are chosen among (at least 2 x num_neighbors)
    regularization: float = 0.01  # ridge pulling the fitted weights towards inverse-distance weights
    #: with skinning weights: metres one unit of skinning-weight distance counts as when choosing
    #: candidates, and the weight of matching the skinning weights in the fit (against the
    #: position, in units of the candidates' spread)
    skin_scale: float = 0.1
    skin_fit: float = 0.3
    #: with skinning weights: the lowest weight of a row's final fit (0: convex combinations)
    min_weight: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "factors", tuple(int(f) for f in self.factors))
        object.__setattr__(self, "counts", tuple(int(c) for c in self.counts))
        if not self.factors or min(self.factors) < 2 or self.num_neighbors < 1:
            raise ValueError(f"invalid hierarchy config {self}")
        if self.counts and (min(self.counts) < 1 or any(a <= b for a, b in zip(self.counts, self.counts[1:]))):
            raise ValueError(f"hierarchy counts must be positive and decreasing, got {self.counts}")

    def level_sizes(self, num_vertices: int) -> Tuple[int, ...]:
        """Vertex counts of the coarser levels for a mesh of ``num_vertices``."""
        sizes = [num_vertices]
        for i in range(len(self.counts) or len(self.factors)):
            ratio = -(-sizes[-1] // (self.factors[i] if i < len(self.factors) else 4))  # ceil: 6890 -> 1723 -> 431
            # a count at or above the finer level's size (a mesh smaller than SMPL) falls back to the ratio
            sizes.append(self.counts[i] if self.counts and self.counts[i] < sizes[-1] else ratio)
        return tuple(sizes[1:])


def body_hierarchy_config(counts: Tuple[int, ...] = ()) -> HierarchyConfig:
    """The parameters for a body model's hierarchy built with its skinning weights and posed bodies
    (``counts`` as :class:`HierarchyConfig`'s): 8 non-zeros per row among 16 candidates, weights
    down to -0.3 (affine within a part; measured in docs/performance.md)."""
    return HierarchyConfig(counts=tuple(counts), num_neighbors=8, num_candidates=16, min_weight=-0.3)


@dataclass
class MeshHierarchy:
    """Index/weight arrays of a mesh hierarchy (level 0 = full mesh).

    ``select[l]`` (``sizes[l+1]``,) indexes level ``l`` vertices kept at level
    ``l+1``; ``select_full[l]`` indexes the *full* mesh for level ``l``.
    ``up_index[l]`` / ``up_weight[l]`` (``sizes[l]``, k) map level ``l+1`` back to
    level ``l``: ``x_l[i] = sum_j up_weight[l][i, j] * x_{l+1}[up_index[l][i, j]]``.
    """

    sizes: Tuple[int, ...]
    select: List[np.ndarray]
    up_index: List[np.ndarray]
    up_weight: List[np.ndarray]
    key: str = ""
    config: HierarchyConfig = field(default_factory=HierarchyConfig)

    @property
    def num_levels(self) -> int:
        return len(self.sizes)

    @property
    def select_full(self) -> List[np.ndarray]:
        out = [np.arange(self.sizes[0], dtype=np.int64)]
        for s in self.select:
            out.append(out[-1][s])
        return out

    def downsample(self, x, level: int):
        """Select level ``level`` vertices from full-mesh ``x`` (..., V, C); numpy or torch."""
        idx = self.select_full[level]
        if _is_torch(x):
            import torch

            return x.index_select(-2, torch.as_tensor(idx, device=x.device))
        return np.take(np.asarray(x), idx, axis=-2)

    def upsample(self, x, from_level: int, to_level: int = 0):
        """Up-sample (..., sizes[from_level], C) to level ``to_level`` (numpy or torch)."""
        for lvl in range(from_level - 1, to_level - 1, -1):
            idx, w = self.up_index[lvl], self.up_weight[lvl]
            if _is_torch(x):
                import torch

                idx_t = torch.as_tensor(idx, device=x.device)
                w_t = torch.as_tensor(w, device=x.device, dtype=x.dtype)
                x = (x[..., idx_t, :] * w_t[..., None]).sum(-2)
            else:
                x = (np.asarray(x)[..., idx, :] * w[..., None]).sum(-2)
        return x

    def upsampling_matrix(self, level: int) -> sp.csr_matrix:
        """Sparse (sizes[level], sizes[level+1]) matrix of ``up_*[level]``."""
        idx, w = self.up_index[level], self.up_weight[level]
        rows = np.repeat(np.arange(idx.shape[0]), idx.shape[1])
        return sp.csr_matrix(
            (w.ravel(), (rows, idx.ravel())), shape=(self.sizes[level], self.sizes[level + 1])
        )

    def dense_from_coarsest(self) -> np.ndarray:
        """(V, Vc) float64 A with full = A @ coarsest, for the root-centred up-sampling of
        :class:`train.model.heads.MeshUpsampler` (centre on the coarse mean, up-sample, add it back)."""
        n_c = self.sizes[-1]
        P = sp.identity(n_c, format="csr", dtype=np.float64)
        for level in range(self.num_levels - 2, -1, -1):
            P = self.upsampling_matrix(level).astype(np.float64) @ P
        P = P.toarray()
        return P - P.sum(axis=1, keepdims=True) / n_c + 1.0 / n_c

    # --- arrays (the cache in train.tasks.hierarchy_cache stores these) -------------
    def to_arrays(self) -> Dict[str, np.ndarray]:
        """Plain arrays (``np.savez`` keywords) that :meth:`from_arrays` reads back."""
        arrays = {"sizes": np.asarray(self.sizes, dtype=np.int64)}
        for i, s in enumerate(self.select):
            arrays[f"select_{i}"] = s
        for i, (ix, w) in enumerate(zip(self.up_index, self.up_weight)):
            arrays[f"up_index_{i}"] = ix
            arrays[f"up_weight_{i}"] = w
        arrays["meta"] = np.asarray(json.dumps({"key": self.key, "config": asdict(self.config)}))
        return arrays

    @classmethod
    def from_arrays(cls, z) -> "MeshHierarchy":
        """The hierarchy of :meth:`to_arrays` output (a dict or an open ``np.load`` archive)."""
        sizes = tuple(int(s) for s in z["sizes"])
        n = len(sizes) - 1
        meta = json.loads(str(z["meta"]))
        return cls(
            sizes=sizes,
            select=[z[f"select_{i}"].astype(np.int64) for i in range(n)],
            up_index=[z[f"up_index_{i}"].astype(np.int64) for i in range(n)],
            up_weight=[z[f"up_weight_{i}"].astype(np.float32) for i in range(n)],
            key=meta["key"],
            config=HierarchyConfig(**meta["config"]),
        )


def _is_torch(x) -> bool:
    return type(x).__module__.startswith("torch")


def hierarchy_key(vertices: np.ndarray, faces: np.ndarray, config: HierarchyConfig,
                  skin_weights: Optional[np.ndarray] = None, posed: Optional[np.ndarray] = None) -> str:
    """SHA-256 over the faces, the template vertices (float32), the skinning weights (float32, when
    given) and the build parameters (the skinning ones only with skinning weights)."""
    h = hashlib.sha256()
    h.update(b"faces:")
    h.update(np.ascontiguousarray(faces, dtype=np.int64).tobytes())
    h.update(b"vertices:")
    h.update(np.ascontiguousarray(vertices, dtype=np.float32).tobytes())
    params = asdict(config)
    if not params["counts"]:  # ratio-built hierarchies keep the keys they had before counts existed
        del params["counts"]
    if params["num_candidates"] == 8:  # the value before it was a parameter: the keys stay
        del params["num_candidates"]
    if skin_weights is None:  # geometry-only hierarchies keep their keys too
        del params["skin_scale"], params["skin_fit"], params["min_weight"]
    else:
        h.update(b"skin:")
        h.update(np.ascontiguousarray(skin_weights, dtype=np.float32).tobytes())
    if posed is not None:  # v2: the sum-to-one row weighted by the number of poses
        h.update(b"posed-v2:")
        h.update(np.ascontiguousarray(posed, dtype=np.float32).tobytes())
    h.update(json.dumps({"config": params, "version": _ALGORITHM_VERSION}, sort_keys=True).encode())
    return h.hexdigest()[:32]


# --- construction -------------------------------------------------------------
def _edges_from_faces(faces: np.ndarray) -> np.ndarray:
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]], 0)
    e = np.sort(e, axis=1)
    e = e[e[:, 0] != e[:, 1]]
    return np.unique(e, axis=0)


def _graph(points: np.ndarray, edges: np.ndarray) -> sp.csr_matrix:
    n = points.shape[0]
    if edges.size == 0:
        return sp.csr_matrix((n, n))
    length = np.linalg.norm(points[edges[:, 0]] - points[edges[:, 1]], axis=1)
    length = np.maximum(length, 1e-12)  # zero-length edges would read as "no edge"
    g = sp.coo_matrix((length, (edges[:, 0], edges[:, 1])), shape=(n, n))
    return (g + g.T).tocsr()


def _farthest_point_sampling(points: np.ndarray, n_keep: int) -> np.ndarray:
    """Deterministic Euclidean FPS starting at vertex 0; returns sorted indices."""
    n = points.shape[0]
    if n_keep >= n:
        return np.arange(n)
    chosen = np.empty(n_keep, dtype=np.int64)
    chosen[0] = 0
    d = np.sum((points - points[0]) ** 2, axis=1)
    for i in range(1, n_keep):
        j = int(np.argmax(d))
        chosen[i] = j
        np.minimum(d, np.sum((points - points[j]) ** 2, axis=1), out=d)
    return np.sort(chosen)


def _coarsen(points: np.ndarray, edges: np.ndarray, n_keep: int, cfg: HierarchyConfig):
    """One level: (selected indices, up_index, up_weight, coarse edges)."""
    n = points.shape[0]
    sel = _farthest_point_sampling(points, n_keep)
    rank = -np.ones(n, dtype=np.int64)
    rank[sel] = np.arange(sel.size)
    coarse = points[sel]

    # geodesic Voronoi cells of the kept vertices (multi-source Dijkstra)
    g = _graph(points, edges)
    _, _, sources = csgraph.dijkstra(g, directed=False, indices=sel, min_only=True, return_predecessors=True)
    owner = np.where(sources >= 0, rank[np.maximum(sources, 0)], -1)
    unreachable = owner < 0  # other connected components without a kept vertex
    tree = cKDTree(coarse)
    if unreachable.any():
        owner[unreachable] = tree.query(points[unreachable])[1]

    # coarse graph: cells that touch along a fine edge
    if edges.size:
        oe = np.sort(owner[edges], axis=1)
        oe = np.unique(oe[oe[:, 0] != oe[:, 1]], axis=0)
    else:
        oe = np.zeros((0, 2), dtype=np.int64)
    m = sel.size
    adj = sp.coo_matrix((np.ones(len(oe)), (oe[:, 0], oe[:, 1])), shape=(m, m))
    adj = ((adj + adj.T) + sp.eye(m)).tocsr()

    k = min(cfg.num_neighbors, m)
    n_cand = min(max(2 * k, cfg.num_candidates), m)
    knn = None
    up_index = np.zeros((n, k), dtype=np.int64)
    up_weight = np.zeros((n, k), dtype=np.float64)
    for i in range(n):
        o = owner[i]
        # candidates: the owning Voronoi cell and the cells touching it
        cand = adj.indices[adj.indptr[o]:adj.indptr[o + 1]]
        if cand.size < k:  # isolated cell (e.g. a loose part): Euclidean neighbours
            if knn is None:
                knn = tree.query(points, k=n_cand)[1].reshape(n, n_cand)
            cand = np.unique(np.concatenate([cand, knn[i]]))
        d2 = np.sum((coarse[cand] - points[i]) ** 2, axis=1)
        cand = cand[np.argsort(d2, kind="stable")[:n_cand]]
        w = _convex_weights(points[i], coarse[cand], cfg.regularization)
        top = np.argsort(-w, kind="stable")[:k]
        w = _convex_weights(points[i], coarse[cand[top]], cfg.regularization)
        up_index[i, : top.size] = cand[top]
        up_weight[i, : top.size] = w
    # kept vertices map exactly onto themselves
    up_index[sel] = np.arange(m)[:, None]
    up_weight[sel] = 0.0
    up_weight[sel, 0] = 1.0
    return sel, up_index, up_weight.astype(np.float32), oe


def _skinned_weights(fine: np.ndarray, coarse: np.ndarray, skin: np.ndarray, sel: np.ndarray,
                     cfg: HierarchyConfig) -> Tuple[np.ndarray, np.ndarray]:
    """(up_index, up_weight) (n, k) of one level within the body's parts.

    fine (S, n, 3): the level's exact vertices in S bodies (template first); coarse (S, m, 3): the
    next coarser level's vertices as the up-sampling receives them (up-sampled from the coarsest);
    skin (n, J); sel (m,) the kept vertices.  Candidates: nearest on the template in [position,
    skin_scale * skinning weights]; weights: convex, matching the positions in every body and
    (``skin_fit``) the skinning weights.
    """
    points = fine[0]
    n, m = points.shape[0], sel.size
    k = min(cfg.num_neighbors, m)
    n_cand = min(max(2 * k, cfg.num_candidates), m)
    feats = np.concatenate([points, cfg.skin_scale * skin], 1)
    cand_all = cKDTree(feats[sel]).query(feats, k=n_cand)[1].reshape(n, n_cand)
    up_index = np.zeros((n, k), dtype=np.int64)
    up_weight = np.zeros((n, k), dtype=np.float64)
    c_pts, c_skin = coarse.transpose(1, 0, 2), skin[sel]   # (m, S, 3)
    f_pts = fine.transpose(1, 0, 2)                         # (n, S, 3)
    for i in range(n):
        cand = cand_all[i]
        w = _convex_weights(f_pts[i], c_pts[cand], cfg.regularization, skin[i], c_skin[cand], cfg.skin_fit)
        top = np.argsort(-w, kind="stable")[:k]
        w = _convex_weights(f_pts[i], c_pts[cand[top]], cfg.regularization, skin[i], c_skin[cand[top]], cfg.skin_fit,
                            cfg.min_weight)
        up_index[i, : top.size] = cand[top]
        up_weight[i, : top.size] = w
    up_index[sel] = np.arange(m)[:, None]
    up_weight[sel] = 0.0
    up_weight[sel, 0] = 1.0
    return up_index, up_weight.astype(np.float32)


def _compute_skinned(points: np.ndarray, skin: np.ndarray, posed: Optional[np.ndarray], cfg: HierarchyConfig):
    """(sizes, select, up_index, up_weight) within the body's parts: the kept vertices as without
    skinning weights (farthest points), the weights fitted from the coarsest level down, each on the
    coarser level as the up-sampling delivers it, so errors do not compound level after level."""
    samples = points[None] if posed is None else np.concatenate([points[None], posed], 0)  # (S, V, 3)
    sizes, select, full = [points.shape[0]], [], [np.arange(points.shape[0])]
    level_points = points
    for n_keep in cfg.level_sizes(points.shape[0]):
        sel = _farthest_point_sampling(level_points, n_keep)
        select.append(sel)
        full.append(full[-1][sel])
        level_points = level_points[sel]
        sizes.append(sel.size)
    n_steps = len(select)
    up_index, up_weight = [None] * n_steps, [None] * n_steps
    received = samples[:, full[-1]]
    for lvl in range(n_steps - 1, -1, -1):
        ui, uw = _skinned_weights(samples[:, full[lvl]], received, skin[full[lvl]], select[lvl], cfg)
        up_index[lvl], up_weight[lvl] = ui, uw
        received = (received[:, ui] * uw.astype(np.float64)[None, :, :, None]).sum(2)
    return sizes, select, up_index, up_weight


def _convex_weights(p: np.ndarray, cand: np.ndarray, reg: float, skin: Optional[np.ndarray] = None,
                    cand_skin: Optional[np.ndarray] = None, skin_fit: float = 0.0,
                    min_weight: float = 0.0) -> np.ndarray:
    """Convex weights (w >= 0, sum 1) whose combination of ``cand`` is closest to ``p``.

    A small ridge pulls towards inverse-distance weights so that the solution is
    unique when more than three candidates enclose ``p``.  With ``skin`` (J,) and ``cand_skin``
    (m, J) the combination's skinning weights are matched too, ``skin_fit`` times as strongly.
    """
    # p (3,) or (S, 3) and cand (m, 3) or (m, S, 3): the same point in S poses, fitted at once
    rel = (cand - p).reshape(cand.shape[0], -1)
    d2 = np.sum(rel ** 2, axis=1)
    if np.any(d2 < 1e-20):
        w = (d2 < 1e-20).astype(np.float64)
        return w / w.sum()
    scale = np.sqrt(d2.mean() / (rel.shape[1] // 3))  # per pose: skin_fit keeps its meaning
    inv = 1.0 / d2
    w0 = inv / inv.sum()
    m = cand.shape[0]
    # weight of the sum-to-one row, growing with the poses' position rows so that it binds as
    # firmly for many poses as for the template alone (10 there)
    rho = 10.0 * np.sqrt(rel.shape[1] // 3)
    rows = [rel.T / scale, rho * np.ones((1, m)), np.sqrt(reg) * np.eye(m)]
    rhs = [np.zeros(rel.shape[1]), [rho], np.sqrt(reg) * w0]
    if skin is not None:
        rows.append(skin_fit * (cand_skin - skin).T)
        rhs.append(np.zeros(skin.shape[0]))
    a, b = np.concatenate(rows, 0), np.concatenate(rhs)
    if min_weight < 0:  # bounded below: w = u + min_weight with u >= 0, still an NNLS
        u, _ = nnls(a, b - min_weight * a.sum(1))
        w = u + min_weight
        return w / w.sum() if abs(w.sum()) > 1e-6 else w0
    w, _ = nnls(a, b)
    s = w.sum()
    return w / s if s > 0 else w0


def _compute(vertices: np.ndarray, faces: np.ndarray, cfg: HierarchyConfig, key: str,
             skin_weights: Optional[np.ndarray] = None, posed: Optional[np.ndarray] = None) -> MeshHierarchy:
    points = vertices.astype(np.float64)
    if skin_weights is not None:
        posed = None if posed is None else np.asarray(posed, np.float64)
        sizes, select, up_index, up_weight = _compute_skinned(points, np.asarray(skin_weights, np.float64), posed, cfg)
        return MeshHierarchy(tuple(sizes), select, up_index, up_weight, key=key, config=cfg)
    edges = _edges_from_faces(faces)
    sizes = [points.shape[0]]
    select, up_index, up_weight = [], [], []
    for n_keep in cfg.level_sizes(points.shape[0]):
        sel, ui, uw, edges = _coarsen(points, edges, n_keep, cfg)
        select.append(sel)
        up_index.append(ui)
        up_weight.append(uw)
        points = points[sel]
        sizes.append(sel.size)
    return MeshHierarchy(tuple(sizes), select, up_index, up_weight, key=key, config=cfg)


def check_mesh(vertices, faces) -> Tuple[np.ndarray, np.ndarray]:
    """(V, 3) float32 vertices and (F, 3) int64 faces (numpy or torch in); bad shapes raise ValueError."""
    vertices = _to_numpy(vertices).astype(np.float32)
    faces = _to_numpy(faces).astype(np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(f"expected vertices (V,3) and faces (F,3), got {vertices.shape}, {faces.shape}")
    if faces.size and (faces.min() < 0 or faces.max() >= vertices.shape[0]):
        raise ValueError("faces index outside the vertex array")
    return vertices, faces


def check_skin_weights(skin_weights, num_vertices: int) -> Optional[np.ndarray]:
    """(V, J) float32 skinning weights (numpy or torch in) or None; a bad shape raises ValueError."""
    if skin_weights is None:
        return None
    w = _to_numpy(skin_weights).astype(np.float32)
    if w.ndim != 2 or w.shape[0] != num_vertices:
        raise ValueError(f"expected skinning weights ({num_vertices}, J), got {w.shape}")
    return w


def check_posed(posed, num_vertices: int, skin) -> Optional[np.ndarray]:
    """(P, V, 3) float32 posed meshes (numpy or torch in) or None; they need skinning weights."""
    if posed is None:
        return None
    if skin is None:
        raise ValueError("posed meshes for the up-sampling fit need skinning weights")
    p = _to_numpy(posed).astype(np.float32)
    if p.ndim != 3 or p.shape[1:] != (num_vertices, 3):
        raise ValueError(f"expected posed meshes (P, {num_vertices}, 3), got {p.shape}")
    return p


def compute_mesh_hierarchy(vertices, faces, config: Optional[HierarchyConfig] = None,
                           skin_weights=None, posed=None) -> MeshHierarchy:
    """The hierarchy of a mesh from its template vertices (V, 3) and faces (F, 3), computed in memory;
    ``skin_weights`` (V, J): up-sample within the body's parts; ``posed`` (P, V, 3): posed meshes
    of the body the up-sampling weights are fitted on besides the template (see the module docstring)."""
    cfg = config or HierarchyConfig()
    vertices, faces = check_mesh(vertices, faces)
    skin = check_skin_weights(skin_weights, vertices.shape[0])
    posed = check_posed(posed, vertices.shape[0], skin)
    return _compute(vertices, faces, cfg, hierarchy_key(vertices, faces, cfg, skin, posed), skin, posed)


def _to_numpy(x) -> np.ndarray:
    if _is_torch(x):
        return x.detach().cpu().numpy()
    return np.asarray(x)
