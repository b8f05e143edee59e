"""Convolution -> BatchNorm -> activation blocks, and the math of running them folded.

In eval mode a BatchNorm is a per-channel affine map, so ``BN(conv(x))`` is one
convolution (or linear layer) with scaled weights and a bias (:func:`fold_batchnorm`).
:func:`train.model.inference.fast_inference` folds them once, and runs the folded
convolutions on channels-last maps, where oneDNN's depthwise and transposed
convolutions are fastest on CPU and a 1x1 convolution is one matrix product over the
pixels (:func:`pointwise_conv`).  Training, autograd, tracing and export see the plain
modules (``torch.jit.freeze`` folds BatchNorm itself).
"""
from __future__ import annotations

from typing import Optional, Tuple

import torch
from torch import nn

__all__ = ["ConvBNAct", "fold_batchnorm", "pointwise_conv", "pointwise_conv_contiguous", "to_channels_last"]


def fold_batchnorm(weight: torch.Tensor, bias: Optional[torch.Tensor], bn: nn.modules.batchnorm._BatchNorm,
                   transposed: bool = False) -> Tuple[torch.Tensor, torch.Tensor]:
    """The (weight, bias) of the one convolution or linear layer equal to ``bn(layer(x))`` with
    ``bn`` in eval mode.

    weight: (C_out, C_in / groups, kh, kw), (C_in, C_out, kh, kw) when ``transposed``, or a linear
    layer's (C_out, C_in); bias: (C_out,) or None.  With s = gamma / sqrt(var + eps): weight * s
    per output channel and (bias - mean) * s + beta.  Computed in float64, returned in the weight's dtype.
    """
    s = bn.running_var.double().add(bn.eps).rsqrt()
    if bn.weight is not None:
        s = s * bn.weight.double()
    shift = -bn.running_mean.double() * s
    if bias is not None:
        shift = shift + bias.double() * s
    if bn.bias is not None:
        shift = shift + bn.bias.double()
    shape = [1] * weight.ndim
    shape[1 if transposed else 0] = -1
    return (weight.double() * s.reshape(shape)).to(weight.dtype), shift.to(weight.dtype)


def to_channels_last(x: torch.Tensor) -> torch.Tensor:
    return x.contiguous(memory_format=torch.channels_last)


def pointwise_conv(x: torch.Tensor, weight_t: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """A 1x1, stride-1 convolution of a channels-last map as one product over its pixels.

    x: (B, C_in, H, W) channels-last; weight_t: (C_in, C_out); bias: (C_out,) ->
    (B, C_out, H, W) channels-last.  At batch 1 on one thread torch sends such a
    convolution to its im2col kernel, whose bias broadcast into a channels-last output
    alone cost more than the product.
    """
    b, _, h, w = x.shape
    y = torch.addmm(bias, x.permute(0, 2, 3, 1).reshape(b * h * w, -1), weight_t)
    return y.view(b, h, w, -1).permute(0, 3, 1, 2)


def pointwise_conv_contiguous(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """The same convolution with a contiguous (NCHW) result, for maps that are sliced by channel next.

    x: (B, C_in, H, W) channels-last; weight: (C_out, C_in); bias: (C_out,) -> (B, C_out, H, W)
    contiguous: ``weight @ x_b`` per sample reads the pixels transposed in place, where
    transposing a channels-last result afterwards cost more than the product.
    """
    b, c, h, w = x.shape
    xt = x.permute(0, 2, 3, 1).reshape(b, h * w, c).transpose(1, 2)
    out = torch.baddbmm(bias[None, :, None], weight.expand(b, *weight.shape), xt)
    return out.view(b, -1, h, w)


class ConvBNAct(nn.Sequential):
    """``conv -> bn [-> act]`` (keys ``0.*``, ``1.*`` like torchvision's Conv2dNormActivation).

    ``conv``: an ``nn.Conv2d`` or ``nn.ConvTranspose2d``; ``act``: e.g. an in-place ``nn.ReLU`` /
    ``nn.Hardswish``, or None.
    """

    def __init__(self, conv: nn.Module, bn: nn.BatchNorm2d, act: Optional[nn.Module] = None):
        if not isinstance(conv, (nn.Conv2d, nn.ConvTranspose2d)):
            raise TypeError(f"ConvBNAct needs a Conv2d or ConvTranspose2d, got {type(conv).__name__}")
        super().__init__(conv, bn, *([act] if act is not None else []))
