"""MobileNetV3 (small / large) implemented in the project.

torchvision cannot be installed beside the CPU torch of this project, so the
network is re-implemented here with torchvision's exact module layout
(``features.<i>.block.<j>...``): a torchvision ``mobilenet_v3_small`` /
``mobilenet_v3_large`` state dict (e.g. the ImageNet weights) loads with
:func:`load_torchvision_state_dict`.  The classifier is not built (the XFormer
uses the feature maps only); its keys are ignored when loading.

``forward`` returns the feature maps at strides 4, 8, 16 and 32 (the last one
after the final 1x1 conv, 576 / 960 channels), channels-last: on CPU oneDNN's
depthwise and transposed convolutions run much faster on that layout, in training
as in inference (``benchmarks/bench_train_step.py`` times both layouts).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, List, Mapping, Tuple

import torch
from torch import nn
from torch.nn import functional as F

from .conv_bn import ConvBNAct, to_channels_last

__all__ = [
    "MobileNetV3",
    "mobilenet_v3_small",
    "mobilenet_v3_large",
    "load_torchvision_state_dict",
]


def _make_divisible(v: float, divisor: int = 8, min_value=None) -> int:
    min_value = min_value or divisor
    new_v = max(min_value, int(v + divisor / 2) // divisor * divisor)
    if new_v < 0.9 * v:
        new_v += divisor
    return new_v


@dataclass(frozen=True)
class _Bneck:
    input_channels: int
    kernel: int
    expanded_channels: int
    out_channels: int
    use_se: bool
    activation: str  # "RE" | "HS"
    stride: int


# (in, kernel, expanded, out, SE, activation, stride): torchvision's tables
_SMALL = [
    _Bneck(16, 3, 16, 16, True, "RE", 2),
    _Bneck(16, 3, 72, 24, False, "RE", 2),
    _Bneck(24, 3, 88, 24, False, "RE", 1),
    _Bneck(24, 5, 96, 40, True, "HS", 2),
    _Bneck(40, 5, 240, 40, True, "HS", 1),
    _Bneck(40, 5, 240, 40, True, "HS", 1),
    _Bneck(40, 5, 120, 48, True, "HS", 1),
    _Bneck(48, 5, 144, 48, True, "HS", 1),
    _Bneck(48, 5, 288, 96, True, "HS", 2),
    _Bneck(96, 5, 576, 96, True, "HS", 1),
    _Bneck(96, 5, 576, 96, True, "HS", 1),
]
_LARGE = [
    _Bneck(16, 3, 16, 16, False, "RE", 1),
    _Bneck(16, 3, 64, 24, False, "RE", 2),
    _Bneck(24, 3, 72, 24, False, "RE", 1),
    _Bneck(24, 5, 72, 40, True, "RE", 2),
    _Bneck(40, 5, 120, 40, True, "RE", 1),
    _Bneck(40, 5, 120, 40, True, "RE", 1),
    _Bneck(40, 3, 240, 80, False, "HS", 2),
    _Bneck(80, 3, 200, 80, False, "HS", 1),
    _Bneck(80, 3, 184, 80, False, "HS", 1),
    _Bneck(80, 3, 184, 80, False, "HS", 1),
    _Bneck(80, 3, 480, 112, True, "HS", 1),
    _Bneck(112, 3, 672, 112, True, "HS", 1),
    _Bneck(112, 5, 672, 160, True, "HS", 2),
    _Bneck(160, 5, 960, 160, True, "HS", 1),
    _Bneck(160, 5, 960, 160, True, "HS", 1),
]


def _bn(c: int) -> nn.BatchNorm2d:
    return nn.BatchNorm2d(c, eps=0.001, momentum=0.01)


def _conv_bn_act(cin, cout, kernel=3, stride=1, groups=1, activation=nn.Hardswish) -> ConvBNAct:
    """conv -> BN -> activation, laid out like torchvision's Conv2dNormActivation."""
    conv = nn.Conv2d(cin, cout, kernel, stride, (kernel - 1) // 2, groups=groups, bias=False)
    return ConvBNAct(conv, _bn(cout), activation(inplace=True) if activation is not None else None)


class SqueezeExcitation(nn.Module):
    def __init__(self, channels: int, squeeze: int):
        super().__init__()
        self.fc1 = nn.Conv2d(channels, squeeze, 1)
        self.fc2 = nn.Conv2d(squeeze, channels, 1)

    def forward(self, x):
        s = F.adaptive_avg_pool2d(x, 1)
        s = F.hardsigmoid(self.fc2(F.relu(self.fc1(s))), inplace=True)
        return x * s


class InvertedResidual(nn.Module):
    def __init__(self, cnf: _Bneck):
        super().__init__()
        act = nn.Hardswish if cnf.activation == "HS" else nn.ReLU
        layers: List[nn.Module] = []
        if cnf.expanded_channels != cnf.input_channels:
            layers.append(_conv_bn_act(cnf.input_channels, cnf.expanded_channels, 1, activation=act))
        layers.append(
            _conv_bn_act(cnf.expanded_channels, cnf.expanded_channels, cnf.kernel, cnf.stride,
                         groups=cnf.expanded_channels, activation=act)
        )
        if cnf.use_se:
            layers.append(SqueezeExcitation(cnf.expanded_channels, _make_divisible(cnf.expanded_channels // 4, 8)))
        layers.append(_conv_bn_act(cnf.expanded_channels, cnf.out_channels, 1, activation=None))
        self.block = nn.Sequential(*layers)
        self.use_res_connect = cnf.stride == 1 and cnf.input_channels == cnf.out_channels

    def forward(self, x):
        y = self.block(x)
        return x + y if self.use_res_connect else y


class MobileNetV3(nn.Module):
    """MobileNetV3 feature extractor returning maps at strides (4, 8, 16, 32)."""

    def __init__(self, arch: str = "small", channels_last: bool = True):
        super().__init__()
        if arch not in ("small", "large"):
            raise ValueError(f"arch must be 'small' or 'large', got {arch!r}")
        setting = _SMALL if arch == "small" else _LARGE
        self.arch = arch
        #: run on channels-last maps (False: torch's default layout, kept for comparison)
        self.channels_last = channels_last
        layers: List[nn.Module] = [_conv_bn_act(3, setting[0].input_channels, 3, 2, activation=nn.Hardswish)]
        stride, taps, channels = 2, [], []
        for i, cnf in enumerate(setting):
            if cnf.stride > 1 and stride >= 4:
                taps.append(len(layers) - 1)  # last layer before the next down-sampling
                channels.append(setting[i - 1].out_channels)
            stride *= cnf.stride
            layers.append(InvertedResidual(cnf))
        last_in = setting[-1].out_channels
        layers.append(_conv_bn_act(last_in, 6 * last_in, 1, activation=nn.Hardswish))
        taps.append(len(layers) - 1)
        channels.append(6 * last_in)
        self.features = nn.Sequential(*layers)
        self.taps: Tuple[int, ...] = tuple(taps)
        self.out_channels: Tuple[int, ...] = tuple(channels)
        self.strides: Tuple[int, ...] = (4, 8, 16, 32)
        self._init_weights()

    def _init_weights(self):
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out")
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def forward(self, x: torch.Tensor) -> List[torch.Tensor]:
        outs = []
        taps = self.taps
        if self.channels_last:
            x = to_channels_last(x)
        for i, layer in enumerate(self.features):
            x = layer(x)
            if i in taps:
                outs.append(x)
        return outs


def mobilenet_v3_small() -> MobileNetV3:
    return MobileNetV3("small")


def mobilenet_v3_large() -> MobileNetV3:
    return MobileNetV3("large")


_IGNORED_PREFIXES = ("classifier.",)
_STRIPPED_PREFIXES = ("module.", "backbone.", "model.", "body.")


def load_torchvision_state_dict(
    backbone: MobileNetV3, state_dict: Mapping[str, torch.Tensor], strict: bool = True
) -> Dict[str, List[str]]:
    """Load a torchvision-format MobileNetV3 state dict (e.g. ImageNet weights).

    Accepts a raw ``torchvision.models.mobilenet_v3_*().state_dict()`` (the
    ``classifier.*`` keys are dropped) and tolerates wrapper prefixes such as
    ``module.`` (DataParallel) or ``backbone.``.  Returns the dropped keys, and
    with ``strict=False`` also the missing/unexpected ones.  The caller reads
    the file (``torch.load(path, map_location="cpu")``); the network never does.
    """
    if "state_dict" in state_dict and isinstance(state_dict["state_dict"], Mapping):
        state_dict = state_dict["state_dict"]
    cleaned, dropped = {}, []
    for k, v in state_dict.items():
        for p in _STRIPPED_PREFIXES:
            if k.startswith(p):
                k = k[len(p):]
        if k.startswith(_IGNORED_PREFIXES):
            dropped.append(k)
            continue
        cleaned[k] = v
    res = backbone.load_state_dict(cleaned, strict=strict)
    return {"dropped": dropped, "missing": list(res.missing_keys), "unexpected": list(res.unexpected_keys)}
