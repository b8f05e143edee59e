"""Token builders of the two branches.

Both branches use the METRO layout: one token per output joint and per coarse
mesh vertex = (global feature) (+) (template 3D coordinate).  A linear layer
on the concatenation equals a linear layer on each part summed, which is how
it is computed (the template part is a constant per token).

* Keypoint branch: SemGCN features of the K keypoints, each concatenated with
  its 2D coordinate; their mean is the keypoint global feature.  The K
  keypoint features are kept as K extra tokens.
* Image branch: the pooled stride-32 backbone map is the global feature; the
  h*w grid cells, each concatenated with its normalised (u, v) centre, are
  extra tokens (Graphormer-style grid tokens).
"""
from __future__ import annotations

import math
from typing import Optional

import torch
from torch import nn

from .gcn import SemGCN, adjacency_from_edges

__all__ = ["fourier_features", "grid_coordinates", "TemplateTokens", "KeypointTokenizer", "ImageTokenizer"]


def fourier_features(xyz: torch.Tensor, octaves: int) -> torch.Tensor:
    """[xyz, sin(2^k pi xyz), cos(2^k pi xyz)] for k < octaves (xyz in metres)."""
    if octaves <= 0:
        return xyz
    freqs = math.pi * (2.0 ** torch.arange(octaves, dtype=xyz.dtype, device=xyz.device))
    ang = xyz[..., None, :] * freqs[:, None]                      # (..., L, 3)
    enc = torch.cat([ang.sin(), ang.cos()], dim=-2).flatten(-2)   # (..., 6L)
    return torch.cat([xyz, enc], dim=-1)


def grid_coordinates(h: int, w: int, like: torch.Tensor) -> torch.Tensor:
    """(h w, 2) normalised (u, v) cell centres of an h x w grid, row-major, in ``like``'s dtype and device."""
    ys = (torch.arange(h, dtype=like.dtype, device=like.device) + 0.5) * (2.0 / h) - 1.0
    xs = (torch.arange(w, dtype=like.dtype, device=like.device) + 0.5) * (2.0 / w) - 1.0
    gy, gx = torch.meshgrid(ys, xs, indexing="ij")
    return torch.stack([gx, gy], dim=-1).reshape(h * w, 2)


class TemplateTokens(nn.Module):
    """tokens[b, t] = W_g g[b] + W_x enc(template[t]) + bias.

    ``enc`` is the raw xyz (``octaves=0``, METRO) or xyz with a Fourier-feature
    encoding, which lets the shared per-token layers give nearby template
    points distinct outputs (see docs/model.md).
    """

    def __init__(self, global_dim: int, d_model: int, octaves: int = 0):
        super().__init__()
        self.octaves = octaves
        self.global_proj = nn.Linear(global_dim, d_model)
        self.coord_proj = nn.Linear(3 + 6 * octaves, d_model, bias=False)

    def positions(self, template: torch.Tensor) -> torch.Tensor:
        """W_x enc(template): (T, d), the per-token part (a constant of a trained network)."""
        return self.coord_proj(fourier_features(template, self.octaves))

    def forward(self, global_feat: torch.Tensor, template: torch.Tensor) -> torch.Tensor:
        return self.global_proj(global_feat)[:, None, :] + self.positions(template)[None]


class KeypointTokenizer(nn.Module):
    """(B, K, 2) keypoints (+ confidence) -> (B, T + K, d) keypoint-branch features F_kp."""

    def __init__(
        self,
        num_keypoints: int,
        skeleton_edges: torch.Tensor,
        d_model: int,
        gcn_hidden: int = 128,
        gcn_blocks: int = 4,
        use_confidence: bool = True,
        octaves: int = 0,
        global_pool: str = "mean",
        keypoint_tokens: bool = True,
    ):
        super().__init__()
        if global_pool not in ("mean", "concat"):
            raise ValueError(f"global_pool must be 'mean' or 'concat', got {global_pool!r}")
        self.num_keypoints = num_keypoints
        self.use_confidence = use_confidence
        self.global_pool = global_pool
        adj = adjacency_from_edges(num_keypoints, skeleton_edges)
        self.gcn = SemGCN(3 if use_confidence else 2, gcn_hidden, gcn_blocks, adj)
        feat = gcn_hidden + 2
        self.template_tokens = TemplateTokens(feat if global_pool == "mean" else feat * num_keypoints, d_model, octaves)
        self.keypoint_proj = nn.Linear(feat, d_model) if keypoint_tokens else None

    def forward(
        self, keypoints: torch.Tensor, confidence: Optional[torch.Tensor], template: torch.Tensor
    ) -> torch.Tensor:
        if self.use_confidence:
            if confidence is None:
                confidence = keypoints.new_ones(keypoints.shape[:2])
            x = torch.cat([keypoints, confidence[..., None]], dim=-1)
        else:
            x = keypoints
        f = torch.cat([self.gcn(x), keypoints], dim=-1)  # (B, K, hidden + 2)
        g = f.mean(dim=1) if self.global_pool == "mean" else f.flatten(1)  # concat: keypoint identity kept
        tokens = self.template_tokens(g, template)
        if self.keypoint_proj is None:
            return tokens
        return torch.cat([tokens, self.keypoint_proj(f)], dim=1)


class ImageTokenizer(nn.Module):
    """Stride-32 feature map (B, C, h, w) -> (B, T [+ h*w], d) image-branch features F_img."""

    #: the cell centres of a map size (an attribute that the inference conversion replaces by a memo)
    grid_coordinates = staticmethod(grid_coordinates)

    def __init__(self, in_channels: int, d_model: int, grid_tokens: bool = True, octaves: int = 0):
        super().__init__()
        self.template_tokens = TemplateTokens(in_channels, d_model, octaves)
        self.grid_tokens = grid_tokens
        if grid_tokens:
            self.grid_proj = nn.Linear(in_channels + 2, d_model)

    def forward(self, feat: torch.Tensor, template: torch.Tensor) -> torch.Tensor:
        b, c, h, w = feat.shape
        tokens = self.template_tokens(feat.mean(dim=(2, 3)), template)
        if not self.grid_tokens:
            return tokens
        grid = feat.flatten(2).transpose(1, 2)  # (B, h*w, C)
        uv = self.grid_coordinates(h, w, feat)[None].expand(b, h * w, 2)
        return torch.cat([tokens, self.grid_proj(torch.cat([grid, uv], dim=-1))], dim=1)
