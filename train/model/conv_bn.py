"""Convolution -> BatchNorm -> activation, with an eager inference path that folds the BatchNorm.

In eval mode a BatchNorm is a per-channel affine map, so ``BN(conv(x))`` is one
convolution with scaled weights and a bias.  The folded weights are computed once and
kept until a parameter or running statistic changes (training, ``load_state_dict``,
``.to()``), and the inference path runs on channels-last feature maps, where oneDNN's
depthwise and transposed convolutions are fastest on CPU and a 1x1 convolution is one
matrix product over the pixels.  Training, autograd, tracing and export see the plain
modules (``torch.jit.freeze`` folds BatchNorm itself); the state dict is the same.
"""
from __future__ import annotations

import contextlib
import functools
import itertools
import threading
from typing import Optional, Tuple

import torch
from torch import nn
from torch.nn import functional as F

from .eager import InferenceCache, eager_inference, tensor_state

_IN_PLACE = {nn.ReLU: F.relu_, nn.Hardswish: functools.partial(F.hardswish, inplace=True)}

__all__ = ["ConvBNAct", "fold_batchnorm", "pointwise_conv", "pointwise_conv_contiguous", "to_channels_last",
           "trusted_folds"]


def fold_batchnorm(weight: torch.Tensor, bias: Optional[torch.Tensor], bn: nn.BatchNorm2d,
                   transposed: bool = False) -> Tuple[torch.Tensor, torch.Tensor]:
    """The (weight, bias) of the one convolution equal to ``bn(conv(x))`` with ``bn`` in eval mode.

    weight: (C_out, C_in / groups, kh, kw), or (C_in, C_out, kh, kw) when ``transposed``;
    bias: (C_out,) or None.  With s = gamma / sqrt(var + eps): weight * s per output
    channel and (bias - mean) * s + beta.  Computed in float64, returned in the weight's dtype.
    """
    s = bn.running_var.double().add(bn.eps).rsqrt()
    if bn.weight is not None:
        s = s * bn.weight.double()
    shift = -bn.running_mean.double() * s
    if bias is not None:
        shift = shift + bias.double() * s
    if bn.bias is not None:
        shift = shift + bn.bias.double()
    shape = (1, -1, 1, 1) if transposed else (-1, 1, 1, 1)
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


class ConvBNAct(InferenceCache, nn.Sequential):
    """``conv -> bn [-> act]`` (keys ``0.*``, ``1.*`` like torchvision's Conv2dNormActivation).

    ``conv``: an ``nn.Conv2d`` or ``nn.ConvTranspose2d`` with zero padding; ``act``: an
    in-place ``nn.ReLU`` / ``nn.Hardswish`` (any module is accepted) or None.
    """

    def __init__(self, conv: nn.Module, bn: nn.BatchNorm2d, act: Optional[nn.Module] = None):
        if not isinstance(conv, (nn.Conv2d, nn.ConvTranspose2d)):
            raise TypeError(f"ConvBNAct needs a Conv2d or ConvTranspose2d, got {type(conv).__name__}")
        super().__init__(conv, bn, *([act] if act is not None else []))
        self._transposed = isinstance(conv, nn.ConvTranspose2d)
        self._pointwise = (not self._transposed and conv.kernel_size == (1, 1) and conv.stride == (1, 1)
                           and conv.padding == (0, 0) and conv.groups == 1)
        self._conv_args = ((conv.stride, conv.padding, conv.output_padding, conv.groups, conv.dilation)
                           if self._transposed else (conv.stride, conv.padding, conv.dilation, conv.groups))
        # the activation as a function on the convolution's fresh output (a module call per block
        # was measurable at batch 1)
        self._act_fn = _IN_PLACE.get(type(act), act)

    def _sources(self) -> Tuple[torch.Tensor, ...]:
        conv, bn = self._modules["0"], self._modules["1"]
        return tuple(t for t in (conv.weight, conv.bias, bn.weight, bn.bias, bn.running_mean, bn.running_var)
                     if t is not None)

    def _folded(self) -> Optional[Tuple[torch.Tensor, torch.Tensor]]:
        """(weight, bias) with the BatchNorm folded in: (C_in, C_out) for a 1x1 convolution,
        else the convolution's weight layout, channels-last; None when the modules cannot be
        folded (a BatchNorm without running statistics, non-zero padding, or modules that
        something like ``torch.ao.quantization.fuse_modules`` swapped in).

        Kept while the source tensors keep their :func:`~train.model.eager.tensor_state` and the
        modules their identity (see :class:`~train.model.eager.InferenceCache`).  The check reads
        the cached tensors directly: going through the modules' attributes cost more than the
        batch-1 convolution's arithmetic.
        """
        if self._cache_valid():
            return self._cache[4]
        conv, bn = self._modules["0"], self._modules["1"]
        if not (type(conv) is (nn.ConvTranspose2d if self._transposed else nn.Conv2d)
                and isinstance(bn, nn.modules.batchnorm._BatchNorm) and bn.track_running_stats
                and conv.padding_mode == "zeros"):
            return None
        src = self._sources()
        w, b = fold_batchnorm(conv.weight, conv.bias, bn, self._transposed)
        w = w.flatten(1).t().contiguous() if self._pointwise else to_channels_last(w)
        self._cache = (src, tensor_state(src), bn.eps, bn, (w, b))
        return w, b

    def _cache_valid(self) -> bool:
        """Whether the present fold still holds: :meth:`_modules_match` and the sources' state."""
        c = self._cache
        return c is not None and self._modules_match(c) and tensor_state(c[0]) == c[1]

    def _modules_match(self, c: tuple) -> bool:
        """The part of the check on cache ``c`` that reads no tensor state: eval mode, the same
        BatchNorm with the same eps, the same convolution weight (:func:`trusted_folds` checks the
        states of all blocks at once and this per block)."""
        return (not self.training and c[3] is self._modules["1"] and c[2] == c[3].eps
                and c[0][0] is self._modules["0"]._parameters.get("weight"))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        epoch = _TRUST.epoch
        if epoch is not None and self.__dict__.get("_trusted") == epoch:  # checked by trusted_folds
            folded = self._cache[4]
        else:
            folded = self._folded() if eager_inference(self) else None
        if folded is None:
            return super().forward(x)
        w, b = folded
        x = to_channels_last(x)
        if self._pointwise:
            y = pointwise_conv(x, w, b)
        elif self._transposed:
            y = F.conv_transpose2d(x, w, b, *self._conv_args)
        else:
            y = F.conv2d(x, w, b, *self._conv_args)
        return y if self._act_fn is None else self._act_fn(y)


class _Trust(threading.local):
    """The epoch of the :func:`trusted_folds` scope this thread is in (None: none)."""

    epoch: Optional[int] = None


_TRUST = _Trust()
_EPOCHS = itertools.count()


@contextlib.contextmanager
def trusted_folds(owner: nn.Module):
    """Around an eager-inference forward of ``owner``: the folds of its ``ConvBNAct`` blocks are
    checked once, all together, instead of once per block call (41 in small_mixed, whose forward
    took 0.8-2.0 ms less for it in alternating in-process rounds on one thread).

    The blocks and the tensors and modules their folds came from are recorded after a forward;
    on the next one, one :func:`~train.model.eager.tensor_state` of all those tensors and an
    identity pass over the blocks (each block's cache, BatchNorm, convolution weight, eps, eval
    mode) decide.  If all still hold, each recorded block is marked with this scope's epoch and
    uses its fold unchecked; a block that is not marked (added since, or any check failed) runs
    its own check.  The epoch is per thread and ends with the scope.
    """
    if not eager_inference(owner):
        yield
        return
    record = owner.__dict__.get("_fold_record")
    epoch = None
    if record is not None:
        blocks, caches, sources, state = record
        if tensor_state(sources) == state and all(
                b._cache is c and b._modules_match(c) for b, c in zip(blocks, caches)):
            epoch = next(_EPOCHS)
            for b in blocks:
                b.__dict__["_trusted"] = epoch
        else:
            record = None
    outer, _TRUST.epoch = _TRUST.epoch, epoch
    try:
        yield
    finally:
        _TRUST.epoch = outer
    if record is None:  # the blocks have just checked and refolded themselves
        blocks = [m for m in owner.modules() if isinstance(m, ConvBNAct) and m._cache_valid()]
        caches = [b._cache for b in blocks]
        sources = [t for c in caches for t in c[0]]
        owner.__dict__["_fold_record"] = (blocks, caches, sources, tensor_state(sources))
