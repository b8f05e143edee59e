"""Transformer pieces: multi-head attention with separate query / key-value inputs,
feed-forward, and a post-norm self-attention encoder layer (the paper writes
the residual as LN(F^MHA + F), i.e. post-norm)."""
from __future__ import annotations

from typing import Optional

import torch
from torch import nn
from torch.nn import functional as F

__all__ = ["DotProductAttention", "MultiHeadAttention", "FeedForward", "SelfAttentionLayer"]


class DotProductAttention(nn.Module):
    """softmax(Q K^T / sqrt(C_h)) V of split heads (B, h, N, C_h), dropout on the weights while
    training; a layer of its own so that :func:`train.model.inference.fast_inference` can swap
    in the kernel that is fastest at each size.  No parameters."""

    def __init__(self, dropout: float = 0.0):
        super().__init__()
        self.dropout = dropout

    def forward(self, q: torch.Tensor, k: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        return F.scaled_dot_product_attention(q, k, v, dropout_p=self.dropout if self.training else 0.0)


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
        self.attention = DotProductAttention(dropout)

    def _split(self, x: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        return x.reshape(b, n, self.num_heads, d // self.num_heads).transpose(1, 2)

    def forward(self, query: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        b, n, d = query.shape
        q = self._split(self.q_proj(query))
        k = self._split(self.k_proj(context))
        v = self._split(self.v_proj(context))
        o = self.attention(q, k, v)
        return self.out_proj(o.transpose(1, 2).reshape(b, n, d))


class FeedForward(nn.Sequential):
    def __init__(self, d_model: int, hidden: int, dropout: float = 0.0):
        super().__init__(nn.Linear(d_model, hidden), nn.GELU(), nn.Dropout(dropout), nn.Linear(hidden, d_model))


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
        x = self.norm1(x + self.drop(self.attn(x, kv)))
        return self.norm2(x + self.drop(self.ffn(x)))
