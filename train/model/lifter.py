"""The MLP lifter of Martinez et al., "A simple yet effective baseline for 3D human
pose estimation" (ICCV 2017): the lifting baseline the keypoint branch is measured
against (docs/model.md).  2D keypoints in, root-relative 3D joints out; no mesh.

Layout as published: Linear(in -> 1024) + BN + ReLU + Dropout(0.5), two residual
blocks of [Linear(1024, 1024)-BN-ReLU-Dropout] x 2, Linear(1024 -> 3 J).  The input
is the same root-centred, scale-normalised 2D as the keypoint branch's
(:mod:`train.model.keypoint_norm`) with the confidence as a third channel, so
missing keypoints are distinguishable from keypoints at the centre.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from .keypoint_norm import normalize_keypoints

__all__ = ["LifterConfig", "MLPLifter"]


@dataclass(frozen=True)
class LifterConfig:
    width: int = 1024          # Martinez et al.: 1024
    num_blocks: int = 2        # residual blocks of two linear layers
    dropout: float = 0.5

    def to_dict(self) -> dict:
        return asdict(self)


class _Block(nn.Sequential):
    def __init__(self, cin: int, cout: int, dropout: float):
        super().__init__(nn.Linear(cin, cout), nn.BatchNorm1d(cout), nn.ReLU(inplace=True), nn.Dropout(dropout))


class _Residual(nn.Module):
    def __init__(self, width: int, dropout: float):
        super().__init__()
        self.body = nn.Sequential(_Block(width, width, dropout), _Block(width, width, dropout))

    def forward(self, x):
        return x + self.body(x)


class MLPLifter(nn.Module):
    """(B, K, 2) keypoints + (B, K) confidence -> (B, J, 3) root-relative joints (root at 0)."""

    def __init__(self, cfg: LifterConfig, num_keypoints: int, num_joints: int, root_index: int = 0):
        super().__init__()
        self.cfg, self.num_joints, self.root_index = cfg, num_joints, int(root_index)
        self.input = _Block(3 * num_keypoints, cfg.width, cfg.dropout)
        self.blocks = nn.Sequential(*[_Residual(cfg.width, cfg.dropout) for _ in range(cfg.num_blocks)])
        self.output = nn.Linear(cfg.width, 3 * num_joints)

    def forward(self, keypoints: torch.Tensor, keypoint_confidence: torch.Tensor = None) -> torch.Tensor:
        if keypoint_confidence is None:
            keypoint_confidence = keypoints.new_ones(keypoints.shape[:2])
        xy, _, _ = normalize_keypoints(keypoints, keypoint_confidence)
        x = torch.cat([xy, keypoint_confidence[..., None]], dim=-1).flatten(1)
        j = self.output(self.blocks(self.input(x))).reshape(-1, self.num_joints, 3)
        return j - j[:, self.root_index:self.root_index + 1]
