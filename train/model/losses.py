"""XFormer training losses (paper section "Loss Functions").

    L_total = L_map + L_kp + L_img + L_cons
    L_branch = w_V L_V + w_J L_J + w_Jreg L_Jreg + w_proj L_proj      (per branch)

* L_map: L1 between predicted and ground-truth heatmaps (Gaussian, sigma = 2
  cells) plus L1 between offset maps, each the L1 norm of the map (sum over
  cells), averaged over the keypoints with their visibility as weight w_k.
  The offset term covers the cells within 2 cells of the keypoint (where the
  ground-truth offset is defined and where decoding reads it; G-RMI practice)
  by default; ``offset_region="all"`` also pulls every other cell to zero, the
  literal reading of the paper, which in our tests collapses the offsets to
  zero (the L1 median of a mostly-zero map).
* L_V: L1 between predicted and ground-truth vertices on every mesh level
  (full, ~1/4, ~1/16; the ground truth of a coarse level is the vertex
  selection of the full ground truth).
* L_J: L1 between root-aligned predicted and ground-truth 3D joints.
* L_Jreg: the same for joints regressed from the predicted full mesh with the
  model's joint regressor W.
* L_proj: L1 between the weak-perspective projection s (X_xy + t) and the 2D
  ground truth: 3D keypoints (keypoint regressor on the predicted mesh) against
  ``keypoints2d``, and/or 3D joints against ``joints2d``.
* L_cons: mean squared difference between F_kp^MHA and F_kp^MLP of every
  cross-modal layer, rows with images only, gradients flowing into both.

Every term is masked per sample (and per joint / keypoint) by what the sample
has, and normalised by the sum of its mask (not the batch size), so adding
samples that lack a label never dilutes that label's term.  Units: metres for
3D, normalised crop coordinates ([-1, 1]) for 2D.  Default weights follow the
METRO/Graphormer practice (see docs/model.md).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Optional, Sequence, Tuple

import torch
from torch import nn

from train.model.heads import project_weak_perspective
from train.model.heatmaps import encode_heatmaps

__all__ = ["LossWeights", "Targets", "XFormerLoss", "masked_l1", "root_align"]


@dataclass(frozen=True)
class LossWeights:
    heatmap: float = 1.0
    offset: float = 1.0
    vertices: float = 100.0
    joints: float = 1000.0
    joints_reg: float = 1000.0
    proj: float = 100.0
    consistency: float = 1.0
    #: weights of the mesh levels in L_V, finest first (full, ~1/4, ~1/16); None = 1 each
    vertex_levels: Optional[Tuple[float, ...]] = None
    keypoint_branch: float = 1.0
    image_branch: float = 1.0


@dataclass
class Targets:
    """Ground truth of a batch; any field may be None (then its terms are zero)."""

    keypoints2d: Optional[torch.Tensor] = None      # (B, K, 2) normalised crop coordinates
    keypoints2d_vis: Optional[torch.Tensor] = None  # (B, K) visibility / confidence in [0, 1]
    joints2d: Optional[torch.Tensor] = None         # (B, J, 2)
    joints2d_vis: Optional[torch.Tensor] = None     # (B, J)
    joints3d: Optional[torch.Tensor] = None         # (B, J, 3) metres
    joints3d_vis: Optional[torch.Tensor] = None     # (B, J) per-joint confidence (0 = no 3D label)
    vertices: Optional[torch.Tensor] = None         # (B, V, 3) metres, same frame as joints3d
    has_vertices: Optional[torch.Tensor] = None     # (B,) 1 where the sample has a mesh


def root_align(x: torch.Tensor, root: int) -> torch.Tensor:
    return x - x[:, root:root + 1]


def _zero(like: torch.Tensor) -> torch.Tensor:
    return like.sum() * 0.0  # keeps the graph connected


_EPS = 1e-8


def masked_l1(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """sum(mask * |pred - target|) / (sum(mask) * C) for (B, N, C) tensors and a (B, N) mask.

    Zero when the mask is empty; targets under a zero mask may hold anything (NaN too).
    """
    m = mask.to(pred.dtype)[..., None]
    target = torch.where(m > 0, target, pred.detach())
    return (m * (pred - target).abs()).sum() / (m.sum() * pred.shape[-1]).clamp_min(_EPS)


def _vis(vis: Optional[torch.Tensor], shape, like: torch.Tensor) -> torch.Tensor:
    if vis is None:
        return like.new_ones(shape)
    return vis.to(like.dtype)


class XFormerLoss(nn.Module):
    """All terms of L_total for an :class:`train.model.XFormerOutput`.

    joint_regressor (J, V): the W of L_Jreg (the joints the model predicts).
    level_index: for each mesh level after the full one, its full-mesh vertex
        indices (``MeshHierarchy.select_full[1:]``).
    keypoint_regressor (K, V): 3D keypoints on the mesh, for L_proj against
        ``keypoints2d``; None skips that part.
    """

    def __init__(
        self,
        joint_regressor: torch.Tensor,
        level_index: Sequence[torch.Tensor],
        keypoint_regressor: Optional[torch.Tensor] = None,
        weights: LossWeights = LossWeights(),
        root_index: int = 0,
        heatmap_sigma: float = 2.0,
        offset_radius: float = 2.0,
        offset_region: str = "disk",
        coarse_joint_regressor: Optional[torch.Tensor] = None,
        coarse_keypoint_regressor: Optional[torch.Tensor] = None,
    ):
        super().__init__()
        if offset_region not in ("disk", "all"):
            raise ValueError("offset_region must be 'disk' or 'all'")
        self.offset_region = offset_region
        self.weights = weights
        self.root_index = int(root_index)
        self.heatmap_sigma = heatmap_sigma
        self.offset_radius = offset_radius
        self.register_buffer("joint_regressor", torch.as_tensor(joint_regressor, dtype=torch.float32), persistent=False)
        self.num_levels = 1 + len(level_index)
        for i, idx in enumerate(level_index):
            self.register_buffer(f"level_index_{i + 1}", torch.as_tensor(idx, dtype=torch.long), persistent=False)
        if len(level_index) > 1:  # positions of each coarser level's vertices within level 1 (nested selections)
            pos_in_1 = {int(v): j for j, v in enumerate(torch.as_tensor(level_index[0]).tolist())}
            for i, idx in enumerate(level_index[1:], start=2):
                loc = torch.as_tensor([pos_in_1[int(v)] for v in torch.as_tensor(idx).tolist()], dtype=torch.long)
                self.register_buffer(f"level_in_1_{i}", loc, persistent=False)
        if keypoint_regressor is not None:
            kr = torch.as_tensor(keypoint_regressor, dtype=torch.float32)
            self.register_buffer("keypoint_regressor", kr, persistent=False)
        else:
            self.keypoint_regressor = None
        # the full-mesh regressors composed with the (linear) up-sampling: the same joints and
        # keypoints from the coarse mesh, when a training step does not build the full mesh
        for name, mat in (("coarse_joint_regressor", coarse_joint_regressor),
                          ("coarse_keypoint_regressor", coarse_keypoint_regressor)):
            self.register_buffer(name, None if mat is None else torch.as_tensor(mat, dtype=torch.float32),
                                 persistent=False)
        levels = weights.vertex_levels
        self.vertex_levels = tuple(float(x) for x in levels) if levels is not None else (1.0,) * self.num_levels
        if len(self.vertex_levels) != self.num_levels:
            raise ValueError(f"vertex_levels needs {self.num_levels} weights (one per mesh level)")

    @classmethod
    def from_assets(cls, assets, hierarchy, weights: LossWeights = LossWeights(), **kw) -> "XFormerLoss":
        # composed regressors only for losses that can skip the full mesh: the dense (V, Vc)
        # up-sampling is start-up work the others never use
        coarse = weights.vertex_levels is not None and not weights.vertex_levels[0]
        up = torch.as_tensor(hierarchy.dense_from_coarsest()) if coarse else None  # (V, Vc) float64

        def compose(reg):
            return None if reg is None or up is None else (torch.as_tensor(reg, dtype=torch.float64) @ up).float()

        return cls(
            assets.joint_regressor,
            [torch.as_tensor(i) for i in hierarchy.select_full[1:]],
            assets.keypoint_regressor,
            weights,
            root_index=assets.root_index,
            coarse_joint_regressor=compose(assets.joint_regressor),
            coarse_keypoint_regressor=compose(assets.keypoint_regressor),
            **kw,
        )

    @property
    def needs_full_mesh(self) -> bool:
        """Whether a training step must build the full mesh (a full-level vertex term, or no composed regressors)."""
        return bool(self.vertex_levels[0]) or self.coarse_joint_regressor is None

    # --- terms ------------------------------------------------------------------------
    def heatmap_terms(self, out, t: Targets) -> Tuple[torch.Tensor, torch.Tensor]:
        """(L1 heatmap, L1 offsets) over image rows with visible 2D keypoints."""
        if out.heatmaps is None or t.keypoints2d is None:
            z = _zero(out.joints)
            return z, z
        heat, off = out.heatmaps, out.offsets
        b, k, h, w = heat.shape
        vis = _vis(t.keypoints2d_vis, (b, k), heat) * out.has_image.to(heat.dtype)[:, None]
        denom = vis.sum().clamp_min(_EPS)
        with torch.no_grad():
            kp = torch.where(vis[..., None] > 0, t.keypoints2d.to(heat.dtype), 0.0)
            gt_heat, gt_off, near = encode_heatmaps(kp, (h, w), vis, self.heatmap_sigma, self.offset_radius)
        l_heat = ((heat - gt_heat).abs().sum(dim=(2, 3)) * vis).sum() / denom
        off_err = (off - gt_off).abs()
        if self.offset_region == "disk":
            off_err = off_err * near[:, :, None]
        l_off = (off_err.sum(dim=(2, 3, 4)) * vis).sum() / denom
        return l_heat, l_off

    def branch_terms(self, branch, t: Targets, row_mask: torch.Tensor) -> Dict[str, torch.Tensor]:
        """L_V, L_J, L_Jreg, L_proj of one branch; ``row_mask`` (B,) selects the rows it predicted."""
        joints = branch.joints
        b, j, _ = joints.shape
        rm = row_mask.to(joints.dtype)
        terms: Dict[str, torch.Tensor] = {}
        z = _zero(joints)

        # L_V over all mesh levels; targets hold the full mesh or only level 1 (and coarser)
        if t.vertices is not None:
            has_v = _vis(t.has_vertices, (b,), joints) * rm
            lv = z
            first = self._target_level(t.vertices.shape[1])
            for lvl, (wl, pred) in enumerate(zip(self.vertex_levels, branch.vertices)):
                if lvl < first or wl == 0:
                    continue
                if pred is None:
                    raise ValueError(f"loss.weights.vertex_levels weights mesh level {lvl}, which was not computed")
                gt = t.vertices if lvl == first else t.vertices.index_select(1, self._level_index(lvl, first))
                mask = has_v[:, None].expand(b, pred.shape[1])
                lv = lv + wl * masked_l1(pred, gt.to(pred.dtype), mask)
            terms["vertices"] = lv
        else:
            terms["vertices"] = z

        # joints and keypoints regressed from the full mesh, or equally from the coarse one
        full = branch.vertices[0]
        if full is None:
            full = branch.vertices[-1]
            jreg, kreg = self.coarse_joint_regressor, self.coarse_keypoint_regressor
        else:
            jreg, kreg = self.joint_regressor, self.keypoint_regressor
        # L_J and L_Jreg (root-aligned)
        if t.joints3d is not None:
            vis3 = _vis(t.joints3d_vis, (b, j), joints) * rm[:, None]
            gt = root_align(t.joints3d.to(joints.dtype), self.root_index)
            terms["joints"] = masked_l1(root_align(joints, self.root_index), gt, vis3)
            reg = torch.matmul(jreg.to(full.dtype), full)
            terms["joints_reg"] = masked_l1(root_align(reg, self.root_index), gt, vis3)
        else:
            terms["joints"] = terms["joints_reg"] = z

        # L_proj through the branch's weak-perspective camera
        lp = z
        if t.keypoints2d is not None and kreg is not None:
            kp3d = torch.matmul(kreg.to(full.dtype), full)
            k = kp3d.shape[1]
            vis2 = _vis(t.keypoints2d_vis, (b, k), joints) * rm[:, None]
            lp = lp + masked_l1(project_weak_perspective(kp3d, branch.camera), t.keypoints2d.to(joints.dtype), vis2)
        if t.joints2d is not None:
            visj = _vis(t.joints2d_vis, (b, j), joints) * rm[:, None]
            lp = lp + masked_l1(project_weak_perspective(joints, branch.camera), t.joints2d.to(joints.dtype), visj)
        terms["proj"] = lp
        return terms

    def _target_level(self, num_target: int) -> int:
        """Which mesh level the vertex targets are (the full mesh, or level 1 read without the rest)."""
        sizes = [int(self.joint_regressor.shape[1])] + [
            int(getattr(self, f"level_index_{lvl}").numel()) for lvl in range(1, self.num_levels)]
        for lvl in range(min(2, len(sizes))):
            if sizes[lvl] == num_target:
                if any(w for w in self.vertex_levels[:lvl]):
                    raise ValueError(f"vertex targets hold mesh level {lvl} ({num_target} vertices) but "
                                     f"loss.weights.vertex_levels {self.vertex_levels} weights a finer level")
                return lvl
        raise ValueError(f"vertex targets have {num_target} vertices; the mesh levels have {sizes}")

    def _level_index(self, lvl: int, first: int) -> torch.Tensor:
        """Indices of level ``lvl``'s vertices within the targets of level ``first``."""
        idx = getattr(self, f"level_index_{lvl}")
        if first == 0:
            return idx
        return getattr(self, f"level_in_1_{lvl}")

    def vertex_targets(self) -> Optional[torch.Tensor]:
        """Full-mesh indices of the vertices the loss reads: level 1 when the full level has weight 0."""
        if self.vertex_levels[0] or self.num_levels < 2:
            return None
        return self.level_index_1

    def consistency_term(self, out) -> torch.Tensor:
        if not out.consistency:
            return _zero(out.joints)
        return sum(((mha - mlp) ** 2).mean() for mha, mlp in out.consistency) / len(out.consistency)

    # --- total --------------------------------------------------------------------------
    def forward(self, out, targets: Targets) -> Tuple[torch.Tensor, Dict[str, torch.Tensor]]:
        w = self.weights
        terms: Dict[str, torch.Tensor] = {}
        l_heat, l_off = self.heatmap_terms(out, targets)
        terms["map/heatmap"], terms["map/offset"] = l_heat, l_off
        total = w.heatmap * l_heat + w.offset * l_off

        ones = torch.ones_like(out.has_image, dtype=out.joints.dtype)
        branches = [("kp", out.kp, ones, w.keypoint_branch)]
        if out.img is not None:
            branches.append(("img", out.img, out.has_image.to(out.joints.dtype), w.image_branch))
        for name, branch, rows, bw in branches:
            bt = self.branch_terms(branch, targets, rows)
            for key, val in bt.items():
                terms[f"{name}/{key}"] = val
            total = total + bw * (
                w.vertices * bt["vertices"] + w.joints * bt["joints"]
                + w.joints_reg * bt["joints_reg"] + w.proj * bt["proj"]
            )
        terms["cons"] = self.consistency_term(out)
        total = total + w.consistency * terms["cons"]
        terms["total"] = total
        return total, terms
