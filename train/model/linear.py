"""A linear layer whose inference calls multiply by a contiguous copy of W^T."""
from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

__all__ = ["Linear"]


class Linear(nn.Linear):
    """``nn.Linear`` (same parameters, same state dict) that, when no gradient is taken, computes
    ``x @ W^T + b`` as one ``addmm`` with W^T stored contiguously.

    ``F.linear`` hands the (out, in) weight to the CPU GEMM as a transposed operand; with W^T laid
    out row-major the same product took 0.55-0.9x the time at every size measured, 1 to 20,000
    rows (1 thread; the 78-token layers of the keypoint branch 1.6-1.8x faster, see docs/model.md).
    The copy is a constant of a trained model: it is kept until the weight changes (version
    counter, storage, dtype or device).  Training and tracing use ``F.linear``.
    """

    _wt = None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if torch.is_grad_enabled() or torch.jit.is_tracing() or torch.jit.is_scripting():
            return F.linear(x, self.weight, self.bias)
        w = self.weight
        key = (w._version, w.data_ptr(), w.dtype, w.device)
        if self._wt is None or self._wt[0] != key:
            self._wt = (key, w.detach().t().contiguous())
        x2 = x.reshape(-1, x.shape[-1])
        y = torch.mm(x2, self._wt[1]) if self.bias is None else torch.addmm(self.bias, x2, self._wt[1])
        return y.view(x.shape[:-1] + (y.shape[-1],))
