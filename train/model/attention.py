"""Transformer pieces: multi-head attention with separate query / key-value inputs,
feed-forward, and a post-norm self-attention encoder layer (the paper writes
the residual as LN(F^MHA + F), i.e. post-norm)."""
from __future__ import annotations

from typing import Optional

import torch
from torch import nn
from torch.nn import functional as F

from .eager import apply_layer_norm, apply_linear, apply_mlp, eager_inference

__all__ = ["MultiHeadAttention", "FeedForward", "SelfAttentionLayer", "dropped"]


#: scores of a call (batch x heads x queries x keys) up to which inference computes attention as
#: two products and a softmax: 0.09 against 0.10 ms for one sample of 78 x 127 tokens, 4 heads,
#: one thread, where the call count decides; above it the fused kernel wins, its score matrices
#: never written out whole (the small preset's 472 x 504 tokens: a forward 23.4-29.4 -> 18.5-21.9
#: ms; 32 samples of 78 x 127 tokens: 8.0 -> 3.1 ms an attention)
PRODUCT_ATTENTION_SCORES = 1 << 17


def dropped(drop: nn.Dropout, x: torch.Tensor) -> torch.Tensor:
    """``drop(x)`` while training with p > 0, else ``x`` without a call (batch-1 inference is
    bound by the number of calls, not by their arithmetic)."""
    return drop(x) if drop.training and drop.p > 0 else x


class MultiHeadAttention(nn.Module):
    """softmax(Q K^T / sqrt(C_t)) V with Q from ``query`` and K, V from ``context``."""

    def __init__(self, d_model: int, num_heads: int, dropout: float = 0.0):
        super().__init__()
        if d_model % num_heads:
            raise ValueError("d_model must be divisible by num_heads")
        self.num_heads = num_heads
        self.q_proj = nn.Linear(d_model, d_model)
        self.k_proj = nn.Linear(d_model, d_model)
        self.v_proj = nn.Linear(d_model, d_model)
        self.out_proj = nn.Linear(d_model, d_model)
        self.dropout = dropout

    def _split(self, x: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        return x.reshape(b, n, self.num_heads, d // self.num_heads).transpose(1, 2)

    def forward(self, query: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        b, n, d = query.shape
        eager = eager_inference(self)
        q = self._split(apply_linear(self.q_proj, query, eager))
        k = self._split(apply_linear(self.k_proj, context, eager))
        v = self._split(apply_linear(self.v_proj, context, eager))
        if eager and q.shape[0] * q.shape[1] * q.shape[2] * k.shape[2] <= PRODUCT_ATTENTION_SCORES:
            o = torch.matmul(torch.matmul(q, k.transpose(-1, -2)).mul_(q.shape[-1] ** -0.5).softmax(-1), v)
        else:
            o = F.scaled_dot_product_attention(q, k, v, dropout_p=self.dropout if self.training else 0.0)
        return apply_linear(self.out_proj, o.transpose(1, 2).reshape(b, n, d), eager)


class FeedForward(nn.Sequential):
    def __init__(self, d_model: int, hidden: int, dropout: float = 0.0):
        super().__init__(nn.Linear(d_model, hidden), nn.GELU(), nn.Dropout(dropout), nn.Linear(hidden, d_model))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        fc1, act, drop, fc2 = self._modules.values()
        if eager_inference(self):  # no dropout there
            return apply_mlp(x, fc1, act, fc2, True)
        return fc2(dropped(drop, act(fc1(x))))


class SelfAttentionLayer(nn.Module):
    """Vanilla (post-norm) transformer encoder layer."""

    def __init__(self, d_model: int, num_heads: int, ffn_dim: int, dropout: float = 0.0):
        super().__init__()
        self.attn = MultiHeadAttention(d_model, num_heads, dropout)
        self.norm1 = nn.LayerNorm(d_model)
        self.ffn = FeedForward(d_model, ffn_dim, dropout)
        self.norm2 = nn.LayerNorm(d_model)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor, context: Optional[torch.Tensor] = None, context_only: bool = False
                ) -> torch.Tensor:
        """x (B, T, d); ``context`` (B, K, d): extra keys / values (or the only ones), not updated."""
        if context is None:
            kv = x
        else:
            kv = context if context_only else torch.cat([x, context], dim=1)
        eager = eager_inference(self)
        x = apply_layer_norm(self.norm1, x + dropped(self.drop, self.attn(x, kv)), eager)
        return apply_layer_norm(self.norm2, x + dropped(self.drop, self.ffn(x)), eager)
