"""Whether a call is being recorded as a graph (scripted, traced, exported or compiled).

The mesh up-sampling multiplies by a sparse matrix, which graph capture cannot record: while a
graph is captured it takes the gather form of the same product (:class:`~train.model.heads.MeshUpsampler`).
The check runs once per up-sampling call, so it reads torch's flags as directly as the public API allows.
"""
from __future__ import annotations

from typing import Callable, Optional, Tuple

import torch

__all__ = ["capturing_graph"]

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
