"""Keypoint decoder: 3 transposed convolutions with U-Net skips -> K heatmaps + 2K offsets at 1/4 res."""
from __future__ import annotations

from typing import List, Sequence, Tuple

import torch
from torch import nn
from torch.nn import functional as F

from .conv_bn import ConvBNAct

__all__ = ["KeypointDecoder"]


class _UpBlock(nn.Module):
    """x2 transposed conv, then fuse the backbone skip of that resolution (concat + 1x1 conv)."""

    def __init__(self, cin: int, cout: int, skip: int):
        super().__init__()
        self.up = ConvBNAct(nn.ConvTranspose2d(cin, cout, kernel_size=4, stride=2, padding=1, bias=False),
                            nn.BatchNorm2d(cout), nn.ReLU(inplace=True))
        self.fuse = ConvBNAct(nn.Conv2d(cout + skip, cout, kernel_size=1, bias=False), nn.BatchNorm2d(cout),
                              nn.ReLU(inplace=True))

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        x = self.up(x)
        if x.shape[-2:] != skip.shape[-2:]:  # inputs that are not multiples of 32
            x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False)
        return self.fuse(torch.cat([x, skip], dim=1))


class KeypointDecoder(nn.Module):
    """Stride-32 features -> 16 -> 8 -> 4, with skips from the backbone at 16, 8 and 4.

    A 1x1 convolution first reduces the stride-32 map (576 / 960 channels) to
    ``channels[0]``, so the first transposed convolution costs 4.5x less.
    Returns heatmaps (B, K, H/4, W/4) and offsets (B, K, 2, H/4, W/4) in cells,
    bounded to [-2, 2] by ``2 tanh``.
    """

    def __init__(self, in_channels: Sequence[int], num_keypoints: int, channels: Sequence[int] = (128, 64, 32)):
        super().__init__()
        if len(in_channels) != 4 or len(channels) != 3:
            raise ValueError("expected 4 backbone levels (strides 4..32) and 3 decoder widths")
        c4, c8, c16, c32 = in_channels
        self.num_keypoints = num_keypoints
        self.reduce = ConvBNAct(nn.Conv2d(c32, channels[0], kernel_size=1, bias=False), nn.BatchNorm2d(channels[0]),
                                nn.ReLU(inplace=True))
        self.up1 = _UpBlock(channels[0], channels[0], c16)
        self.up2 = _UpBlock(channels[0], channels[1], c8)
        self.up3 = _UpBlock(channels[1], channels[2], c4)
        self.head = nn.Conv2d(channels[2], 3 * num_keypoints, kernel_size=1)
        nn.init.normal_(self.head.weight, std=1e-3)
        nn.init.zeros_(self.head.bias)

    def forward(self, feats: List[torch.Tensor]) -> Tuple[torch.Tensor, torch.Tensor]:
        s4, s8, s16, s32 = feats
        x = self.up1(self.reduce(s32), s16)
        x = self.up2(x, s8)
        x = self.up3(x, s4)
        out = self.head(x)
        b, _, h, w = out.shape
        k = self.num_keypoints
        heat = out[:, :k]
        off = 2.0 * torch.tanh(out[:, k:]).reshape(b, k, 2, h, w)
        return heat, off
