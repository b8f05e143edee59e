"""Backbone factory: in-project MobileNetV3, optional timm / torchvision models.

Every backbone maps an image (B, 3, H, W) to four feature maps at strides
(4, 8, 16, 32) and exposes ``out_channels`` (4-tuple).  timm and torchvision
are never required: they are imported only when such a backbone is asked for.
"""
from __future__ import annotations

from typing import List, Tuple

import torch
from torch import nn

from .mobilenetv3 import MobileNetV3

__all__ = ["build_backbone", "TimmBackbone", "TorchvisionResNet", "IN_PROJECT_BACKBONES"]

IN_PROJECT_BACKBONES = ("mobilenet_v3_small", "mobilenet_v3_large")
_STRIDES = (4, 8, 16, 32)


class TimmBackbone(nn.Module):
    """``timm.create_model(name, features_only=True)`` restricted to strides 4..32 (e.g. hrnet_w64)."""

    def __init__(self, name: str, pretrained: bool = False):
        super().__init__()
        try:
            import timm
        except ImportError as e:  # pragma: no cover - depends on the environment
            raise ImportError(f"backbone 'timm:{name}' needs timm, which is not installed") from e
        self.body = timm.create_model(name, features_only=True, pretrained=pretrained)
        red = list(self.body.feature_info.reduction())
        ch = list(self.body.feature_info.channels())
        missing = [s for s in _STRIDES if s not in red]
        if missing:
            raise ValueError(f"timm model {name} has no features at strides {missing}")
        # the last map at each stride
        self.indices = [max(i for i, r in enumerate(red) if r == s) for s in _STRIDES]
        self.out_channels: Tuple[int, ...] = tuple(ch[i] for i in self.indices)

    def forward(self, x: torch.Tensor) -> List[torch.Tensor]:
        feats = self.body(x)
        return [feats[i] for i in self.indices]


class TorchvisionResNet(nn.Module):
    """A torchvision ResNet (e.g. resnet50) as a 4-level feature extractor."""

    def __init__(self, name: str = "resnet50", weights=None):
        super().__init__()
        try:
            import torchvision
        except ImportError as e:  # pragma: no cover - depends on the environment
            raise ImportError(f"backbone 'torchvision:{name}' needs torchvision, which is not installed") from e
        net = getattr(torchvision.models, name)(weights=weights)
        self.stem = nn.Sequential(net.conv1, net.bn1, net.relu, net.maxpool)
        self.layer1, self.layer2, self.layer3, self.layer4 = net.layer1, net.layer2, net.layer3, net.layer4
        with torch.no_grad():
            was = self.training
            self.eval()
            outs = self.forward(torch.zeros(1, 3, 64, 64))
            self.train(was)
        self.out_channels: Tuple[int, ...] = tuple(o.shape[1] for o in outs)

    def forward(self, x: torch.Tensor) -> List[torch.Tensor]:
        x = self.stem(x)
        c2 = self.layer1(x)
        c3 = self.layer2(c2)
        c4 = self.layer3(c3)
        c5 = self.layer4(c4)
        return [c2, c3, c4, c5]


def build_backbone(name: str) -> nn.Module:
    """``mobilenet_v3_small`` | ``mobilenet_v3_large`` | ``timm:<name>`` | ``torchvision:<resnet>``."""
    if name == "mobilenet_v3_small":
        return MobileNetV3("small")
    if name == "mobilenet_v3_large":
        return MobileNetV3("large")
    if name.startswith("timm:"):
        return TimmBackbone(name[len("timm:"):])
    if name.startswith("torchvision:"):
        return TorchvisionResNet(name[len("torchvision:"):])
    raise ValueError(
        f"unknown backbone {name!r}: use one of {IN_PROJECT_BACKBONES}, 'timm:<name>' or 'torchvision:<name>'"
    )
