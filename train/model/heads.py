"""Output heads: 3D joints, coarse vertices, weak-perspective camera; mesh up-sampling."""
from __future__ import annotations

import math
import warnings
from typing import List, Optional, Sequence, Tuple

import numpy as np
import scipy.sparse as sp
import torch
from torch import nn
from torch.nn import functional as F

from .graph_capture import capturing_graph

__all__ = ["BranchHead", "MeshUpsampler", "positive_scale", "project_weak_perspective"]


def project_weak_perspective(points: torch.Tensor, camera: torch.Tensor) -> torch.Tensor:
    """x2d = s * (X[..., :2] + t) with camera (B, 3) = (s, tx, ty); points (B, N, 3)."""
    return camera[:, None, :1] * (points[..., :2] + camera[:, None, 1:])


class BranchHead(nn.Module):
    """Tokens (B, T, d) -> joints (B, J, 3), coarse vertices (B, Vc, 3), camera (B, 3).

    Joint / vertex tokens share one linear layer each (the token's identity is
    in its template-coordinate embedding).  With ``template_residual`` the
    output is template + offset.  The camera comes from the mean of the joint
    and vertex tokens; its scale is softplus-positive and starts at
    ``cam_scale_init``.
    """

    def __init__(self, d_model: int, num_joints: int, num_coarse: int, cam_scale_init: float = 0.9,
                 template_residual: bool = True):
        super().__init__()
        self.num_joints = num_joints
        self.num_coarse = num_coarse
        self.template_residual = template_residual
        self.joint_fc = nn.Linear(d_model, 3)
        self.vertex_fc = nn.Linear(d_model, 3)
        self.cam_fc = nn.Linear(d_model, 3)
        for fc in (self.joint_fc, self.vertex_fc, self.cam_fc):
            nn.init.normal_(fc.weight, std=1e-3)
            nn.init.zeros_(fc.bias)
        with torch.no_grad():  # softplus^-1(s0)
            self.cam_fc.bias[0] = cam_scale_init + math.log(-math.expm1(-cam_scale_init))

    def forward(self, tokens: torch.Tensor, template: torch.Tensor):
        j, v = self.num_joints, self.num_coarse
        joints = self.joint_fc(tokens[:, :j])
        coarse = self.vertex_fc(tokens[:, j:j + v])
        if self.template_residual:
            joints = joints + template[None, :j]
            coarse = coarse + template[None, j:j + v]
        cam = self.cam_fc(tokens[:, : j + v].mean(dim=1))
        return joints, coarse, positive_scale(cam)


def positive_scale(cam: torch.Tensor) -> torch.Tensor:
    """(B, 3) raw camera -> (softplus(s), tx, ty)."""
    return torch.cat([F.softplus(cam[:, :1]), cam[:, 1:]], dim=1)


class MeshUpsampler(nn.Module):
    """Fixed sparse (k non-zeros per row) up-sampling coarse -> ... -> full.

    ``up_index[l]`` / ``up_weight[l]`` (n_l, k) map level l+1 to level l (level 0 =
    full mesh), as built by :func:`train.model.mesh_hierarchy.compute_mesh_hierarchy`.
    Each step is ``x_l = U_l x_{l+1} + (1 - U_l 1) r`` with ``r`` the coarse mean: up-sampling
    the mesh centred on its mean and moving it back, so matrices whose rows do not sum to
    one stay translation equivariant.  The hierarchy's own float32 weights sum to one per row
    within float32 rounding, so for float32 input the correction (at most two float32 roundings
    of ``r``) is left out; a broadcast add over the full mesh cost as much as the product.

    Three equivalent ways to compute a step, each the fastest where it is used (1 thread,
    the 13,348-vertex open mesh): a CSR product with int32 indices (no index conversion per
    call) for up to ``BAG_MIN_COLUMNS`` columns (batch x 3), an ``embedding_bag`` weighted
    sum above it (3x faster than CSR at batch 128), and a gather + weighted sum while
    tracing / exporting or with learnable weights.
    """

    BAG_MIN_COLUMNS = 24  # batch 8 and up: embedding_bag; below: CSR

    def __init__(self, up_index: Sequence[torch.Tensor], up_weight: Sequence[torch.Tensor], learnable: bool = False):
        super().__init__()
        self.num_steps = len(up_index)
        self.learnable = learnable
        self._csr_shapes = {}
        self._max_offset = []
        for lvl, (idx, w) in enumerate(zip(up_index, up_weight)):
            idx = torch.as_tensor(idx, dtype=torch.long)
            w = torch.as_tensor(w, dtype=torch.float32)
            self.register_buffer(f"index_{lvl}", idx, persistent=False)
            if learnable:
                self.register_parameter(f"weight_{lvl}", nn.Parameter(w.clone()))
            else:
                self.register_buffer(f"weight_{lvl}", w, persistent=False)
            n, k = idx.shape
            # 1 - row sum, per row: the weight of the coarse mean (zero for affine rows)
            offset = (1.0 - w.double().sum(dim=1)).float()[:, None]
            self.register_buffer(f"offset_{lvl}", offset, persistent=False)
            self._max_offset.append(float(offset.abs().max()) if n else 0.0)
            self.register_buffer(f"bag_offsets_{lvl}", torch.arange(0, n * k, k, dtype=torch.long), persistent=False)
            # canonical CSR (sorted, unique columns, no explicit zeros) of the same matrix
            m = int(idx.max()) + 1 if idx.numel() else 0
            csr = sp.csr_matrix(
                (w.numpy().ravel(), (np.repeat(np.arange(n), k), idx.numpy().ravel())), shape=(n, m)
            )
            csr.sum_duplicates()
            csr.eliminate_zeros()
            csr.sort_indices()
            self._register_csr(str(lvl), csr)
        self.sizes = tuple(int(getattr(self, f"index_{lvl}").shape[0]) for lvl in range(self.num_steps))
        self._csr_cache = {}

    def _register_csr(self, name: str, csr) -> None:
        # int32 indices: with int64 ones the CPU kernel converts them on every call
        self.register_buffer(f"crow_{name}", torch.as_tensor(csr.indptr.astype(np.int32)), persistent=False)
        self.register_buffer(f"col_{name}", torch.as_tensor(csr.indices.astype(np.int32)), persistent=False)
        self.register_buffer(f"val_{name}", torch.as_tensor(csr.data, dtype=torch.float32), persistent=False)
        self._csr_shapes[name] = csr.shape

    def _path(self, x: torch.Tensor) -> str:
        """How the steps of a (B, m, 3) input are computed: "gather", "csr" or "bag"."""
        if x.device.type not in ("cpu", "cuda"):  # no CSR matmul there
            return "gather"
        if self.learnable or capturing_graph():
            return "gather"
        return "bag" if x.shape[0] * x.shape[2] >= self.BAG_MIN_COLUMNS else "csr"

    def _csr(self, name: str, dtype: torch.dtype) -> torch.Tensor:
        """The fixed matrix of step ``name`` ("0", "1", ...) as a torch CSR tensor, built once per
        dtype and device."""
        crow = getattr(self, f"crow_{name}")
        key = (name, dtype, crow.device)
        mat = self._csr_cache.get(key)
        if mat is None:
            with warnings.catch_warnings():  # "CSR support is in beta": CSR @ dense (+ backward) is all we use
                warnings.simplefilter("ignore", UserWarning)
                mat = torch.sparse_csr_tensor(crow, getattr(self, f"col_{name}"),
                                              getattr(self, f"val_{name}").to(dtype), self._csr_shapes[name],
                                              check_invariants=False)
            self._csr_cache[key] = mat
        return mat

    def _offset(self, lvl: int) -> torch.Tensor:
        """(n_l, 1) weight of the coarse mean, 1 - row sum (recomputed for learnable weights)."""
        if self.learnable:
            return 1.0 - getattr(self, f"weight_{lvl}").sum(dim=1, keepdim=True)
        return getattr(self, f"offset_{lvl}")

    def _step(self, x: torch.Tensor, lvl: int, path: str) -> torch.Tensor:
        """U_l x: (B, m, c) -> (B, n_l, c)."""
        b, m, c = x.shape
        idx = getattr(self, f"index_{lvl}")
        if path == "gather":
            w = getattr(self, f"weight_{lvl}").to(x.dtype)
            n, k = idx.shape
            g = x.index_select(1, idx.reshape(-1)).reshape(b, n, k, c)
            return torch.einsum("bnkc,nk->bnc", g, w)
        if path == "csr" and b == 1:  # the same product on the sample's own (m, c) view: two view calls fewer
            return (self._csr(str(lvl), x.dtype) @ x[0])[None]
        table = x.transpose(0, 1).reshape(m, b * c)  # a view at batch 1
        if path == "csr":
            y = self._csr(str(lvl), x.dtype) @ table
        else:
            y = F.embedding_bag(idx.reshape(-1), table, getattr(self, f"bag_offsets_{lvl}"), mode="sum",
                                per_sample_weights=getattr(self, f"weight_{lvl}").reshape(-1).to(x.dtype))
        return y.reshape(idx.shape[0], b, c).transpose(0, 1)

    def forward(self, coarse: torch.Tensor, finest: int = 0) -> Tuple[Optional[torch.Tensor], ...]:
        """(B, Vc, 3) -> (full, ..., coarse): one tensor per level, finest first.

        Levels finer than ``finest`` are not computed (None): training that reads no
        full-mesh targets skips the largest product of the network.
        """
        path = self._path(coarse)
        eps = torch.finfo(coarse.dtype).eps
        # learnable rows drift off one while training: their correction is always applied
        has_offset = [self.learnable or d > 2.0 * eps for d in self._max_offset]
        root = coarse.mean(dim=1, keepdim=True) if any(has_offset) else None
        x = coarse
        levels: List[Optional[torch.Tensor]] = [coarse]
        for lvl in range(self.num_steps - 1, -1, -1):
            if lvl < finest:
                levels.append(None)
                continue
            x = self._step(x, lvl, path)
            if has_offset[lvl]:
                x = torch.addcmul(x, self._offset(lvl).to(x.dtype), root)
            levels.append(x)
        return tuple(reversed(levels))
