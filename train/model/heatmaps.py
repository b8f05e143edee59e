"""Keypoint heatmap + offset encoding/decoding (paper: sigma = 2, offsets in [-2, 2]).

Coordinate convention (used everywhere in the trainer): 2D keypoints are in
*normalised crop coordinates* ``n`` in [-1, 1], where -1 / +1 are the outer edges
of the first / last pixel (``n = 2 (x + 0.5) / W - 1`` for a pixel-centre
coordinate ``x``).  A heatmap cell ``(i, j)`` of an ``h x w`` map has its centre
at ``n = 2 (j + 0.5) / w - 1`` (and likewise for ``i`` / ``h``), so the same
formula maps between crops and heatmaps of any resolution.
"""
from __future__ import annotations

from typing import Tuple

import torch

__all__ = ["normalized_to_grid", "grid_to_normalized", "decode_heatmaps", "encode_heatmaps"]


def normalized_to_grid(n: torch.Tensor, size: int) -> torch.Tensor:
    """[-1, 1] -> continuous cell coordinates (cell centres at integers)."""
    return (n + 1.0) * (0.5 * size) - 0.5


def grid_to_normalized(g: torch.Tensor, size: int) -> torch.Tensor:
    return (g + 0.5) * (2.0 / size) - 1.0


def decode_heatmaps(heatmaps: torch.Tensor, offsets: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
    """Argmax location + offset at that location.

    heatmaps (B, K, h, w), offsets (B, K, 2, h, w) with (dx, dy) in cells.
    Returns keypoints (B, K, 2) in normalised coordinates and the confidence
    (B, K) = heatmap maximum clamped to [0, 1].  Differentiable in the offsets.
    """
    b, k, h, w = heatmaps.shape
    flat = heatmaps.reshape(b, k, h * w)
    conf, idx = flat.max(dim=-1)
    iy = torch.div(idx, w, rounding_mode="floor")
    ix = idx - iy * w
    off = offsets.reshape(b, k, 2, h * w).gather(-1, idx[:, :, None, None].expand(b, k, 2, 1))[..., 0]
    gx = ix.to(offsets.dtype) + off[..., 0]
    gy = iy.to(offsets.dtype) + off[..., 1]
    kp = torch.stack([grid_to_normalized(gx, w), grid_to_normalized(gy, h)], dim=-1)
    return kp, conf.clamp(0.0, 1.0)


def encode_heatmaps(
    keypoints: torch.Tensor,
    size: Tuple[int, int],
    visibility: torch.Tensor = None,
    sigma: float = 2.0,
    radius: float = 2.0,
) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Ground-truth maps for keypoints (B, K, 2) in normalised coordinates.

    Heatmaps: a Gaussian (std ``sigma`` cells, peak 1 at the sub-cell keypoint
    location).  Offsets (B, K, 2, h, w): keypoint - cell centre, in cells, where
    that distance is below ``radius``, zero elsewhere.  Invisible keypoints
    (``visibility == 0``) get all-zero maps.  Also returns the disk mask
    (B, K, h, w): 1 where the cell is within ``radius`` of a visible keypoint.
    """
    h, w = size
    dtype, device = keypoints.dtype, keypoints.device
    gx = normalized_to_grid(keypoints[..., 0], w)[..., None, None]  # (B, K, 1, 1)
    gy = normalized_to_grid(keypoints[..., 1], h)[..., None, None]
    xs = torch.arange(w, dtype=dtype, device=device)[None, None, None, :]
    ys = torch.arange(h, dtype=dtype, device=device)[None, None, :, None]
    dx, dy = gx - xs, gy - ys  # (B, K, h, w)
    d2 = dx * dx + dy * dy
    heat = torch.exp(-d2 / (2.0 * sigma * sigma))
    near = (d2 < radius * radius).to(dtype)
    off = torch.stack([dx * near, dy * near], dim=2)
    if visibility is not None:
        v = (visibility > 0).to(dtype)
        heat = heat * v[..., None, None]
        off = off * v[..., None, None, None]
        near = near * v[..., None, None]
    return heat, off, near
