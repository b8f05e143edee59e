"""When a module may take its eager inference path, and the leaf calls that path makes.

Several modules compute the same function two ways: the plain one, which autograd,
tracing, ONNX export and ``torch.compile`` see, and a faster one for eager inference
(BatchNorm folded into the convolution, a CSR product, cached constants).  These
predicates say which one applies.  They run once per block call (~60 times per
backbone forward), so they read torch's flags as directly as the public API allows.

A batch-1 forward is bound by its number of calls, and a module call costs a few
microseconds on top of its operator's: on the eager path the ``apply_*`` helpers apply plain
``nn.Linear`` / ``nn.LayerNorm`` / ``nn.GELU`` leaves as functions on their parameters (any
other module is called).  Forward hooks on those leaves therefore run only on the plain path.
"""
from __future__ import annotations

import operator
from typing import Callable, Iterable, Optional, Tuple

import torch
from torch import nn
from torch.nn import functional as F

__all__ = ["InferenceCache", "apply_layer_norm", "apply_linear", "apply_mlp", "capturing_graph",
           "eager_inference", "tensor_state"]

_VERSION = operator.attrgetter("_version")
_DATA_PTR = operator.methodcaller("data_ptr")

_onnx_exporting: Optional[Callable[[], bool]] = None


def _resolve_onnx_check() -> Callable[[], bool]:
    """``torch.onnx.is_in_onnx_export`` re-imports two modules on every call (2.3 us here,
    against 0.3 us for reading their flags); read the flags where torch keeps them."""
    global _onnx_exporting
    try:
        from torch.onnx._internal.exporter import _flags
        from torch.onnx._internal.torchscript_exporter._globals import GLOBALS

        def check() -> bool:
            return bool(GLOBALS.in_onnx_export or _flags._is_onnx_exporting)
    except ImportError:  # another torch layout: the public function
        check = torch.onnx.is_in_onnx_export
    _onnx_exporting = check
    return check


def _never() -> bool:
    return False


def _compiler_checks() -> Tuple[Callable[[], bool], Callable[[], bool]]:
    """(is compiling, is exporting) of this torch: ``torch.compiler``'s from 2.3 / 2.5 on, dynamo's
    flag before (torch 2.0 - 2.2 have no ``torch.compiler.is_compiling``, < 2.5 no ``is_exporting``)."""
    compiler = getattr(torch, "compiler", None)
    compiling = getattr(compiler, "is_compiling", None)
    if compiling is None:
        dynamo = getattr(torch, "_dynamo", None)
        compiling = getattr(dynamo, "is_compiling", None) or _never
    return compiling, getattr(compiler, "is_exporting", None) or _never


_IS_COMPILING, _IS_EXPORTING = _compiler_checks()


def capturing_graph() -> bool:
    """True while the call is being scripted, traced, exported (ONNX, ``torch.export``) or compiled."""
    if torch.jit.is_scripting() or torch.jit.is_tracing():
        return True
    if _IS_COMPILING() or _IS_EXPORTING():
        return True
    return (_onnx_exporting or _resolve_onnx_check())()


def eager_inference(module: nn.Module) -> bool:
    """True for an eval-mode call without autograd that no graph capture records."""
    return not module.training and not torch.is_grad_enabled() and not capturing_graph()


def apply_layer_norm(norm: nn.Module, x: torch.Tensor, eager: bool) -> torch.Tensor:
    """``norm(x)``; on the eager inference path (``eager``) an ``nn.LayerNorm`` is applied as the
    function on its parameters: a batch-1 forward is bound by calls, module calls included."""
    if eager and type(norm) is nn.LayerNorm:
        p = norm._parameters
        return F.layer_norm(x, norm.normalized_shape, p["weight"], p["bias"], norm.eps)
    return norm(x)


def apply_linear(fc: nn.Module, x: torch.Tensor, eager: bool) -> torch.Tensor:
    """``fc(x)``; on the eager inference path an ``nn.Linear`` is applied as the function (see
    :func:`apply_layer_norm`)."""
    if eager and type(fc) is nn.Linear:
        p = fc._parameters
        return F.linear(x, p["weight"], p["bias"])
    return fc(x)


def apply_mlp(x: torch.Tensor, fc1: nn.Module, act: nn.Module, fc2: nn.Module, eager: bool) -> torch.Tensor:
    """``fc2(act(fc1(x)))``, with :func:`apply_linear` and a functional ``nn.GELU`` on the eager path."""
    h = apply_linear(fc1, x, eager)
    h = F.gelu(h, approximate=act.approximate) if eager and type(act) is nn.GELU else act(h)
    return apply_linear(fc2, h, eager)


def tensor_state(tensors: Iterable[torch.Tensor]) -> Tuple[int, ...]:
    """The versions and data pointers of ``tensors``: an in-place change (optimiser step, running
    statistics, ``load_state_dict``) or a storage swap (``.data = ...``) of any of them changes it.
    Edits through ``.data`` bypass the version counter (see :class:`InferenceCache`)."""
    tensors = tuple(tensors)
    return tuple(map(_VERSION, tensors)) + tuple(map(_DATA_PTR, tensors))


class InferenceCache:
    """Mixin for modules that keep tensors derived from their parameters in ``self._cache`` for
    eager inference (folded weights, normalised adjacency, template embeddings).

    Each module checks :func:`tensor_state` of its sources before using the cache; these
    hooks drop it where the sources may be swapped without that state showing it:
    ``.train()`` / ``.eval()``, ``.to()`` / ``.double()`` and state-dict loading.  Code that
    writes weights through ``.data`` (some EMA helpers) must call ``.eval()`` before inferring.
    """

    _cache = None

    def _cached(self, key: tuple, compute: Callable[[], object]):
        """``compute()`` (a tensor or a tuple of tensors), kept detached under ``key`` while autograd
        is off (a view of a parameter would still require grad, which tracing rejects as a constant);
        with autograd on it is computed each call and nothing is kept."""
        if torch.is_grad_enabled():
            self._cache = None
            return compute()
        c = self._cache
        if c is None or c[0] != key:
            value = compute()
            value = tuple(t.detach() for t in value) if isinstance(value, tuple) else value.detach()
            c = self._cache = (key, value)
        return c[1]

    def train(self, mode: bool = True):
        self._cache = None
        return super().train(mode)

    def _apply(self, *args, **kwargs):
        self._cache = None
        return super()._apply(*args, **kwargs)

    def _load_from_state_dict(self, *args, **kwargs):
        self._cache = None
        return super()._load_from_state_dict(*args, **kwargs)
