"""When a module may take its eager inference path.

Several modules compute the same function two ways: the plain one, which autograd,
tracing, ONNX export and ``torch.compile`` see, and a faster one for eager inference
(BatchNorm folded into the convolution, a CSR product, cached constants).  These
predicates say which one applies.
"""
from __future__ import annotations

import torch
from torch import nn

__all__ = ["capturing_graph", "eager_inference"]


def capturing_graph() -> bool:
    """True while the call is being scripted, traced, exported to ONNX or compiled."""
    if torch.jit.is_scripting() or torch.jit.is_tracing() or torch.onnx.is_in_onnx_export():
        return True
    compiler = getattr(torch, "compiler", None)
    return compiler is not None and compiler.is_compiling()


def eager_inference(module: nn.Module) -> bool:
    """True for an eval-mode call without autograd that no graph capture records."""
    return not module.training and not torch.is_grad_enabled() and not capturing_graph()
