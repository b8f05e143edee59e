"""XFormer block: N_f front self-attention, N_c cross-modal attention, N_b back
self-attention, per branch, with the modality switch in every cross-modal layer.

Cross-modal layer (eqs. 1-4 of the paper)::

    F_img^MHA = softmax(Q_img K_kp^T / sqrt(C_t)) V_kp
    F_kp^MHA  = softmax(Q_kp K_img^T / sqrt(C_t)) V_img
    F_kp^MLP  = MLP(F_kp)                                  (modality switch)
    F_img^att = LN(F_img^MHA + F_img)
    F_kp^att  = LN(F_kp^MHA + F_kp)   if the sample has an image
                LN(F_kp^MLP + F_kp)   otherwise

each followed by the usual feed-forward sub-layer (LN(FFN(x) + x)).  Both
directions read the layer's inputs (not each other's outputs).

Image-less samples never enter the image side: ``f_img`` holds only the
samples with images and ``img_index`` says which rows of ``f_kp`` they are
(``None``: every row has an image).

Module names keep everything that needs an image under ``image_side`` /
``img_front`` / ``img_back``, so the keypoint-only model is the same module
tree without those (see :mod:`train.model.transfer`).
"""
from __future__ import annotations

from typing import List, Optional, Tuple

import torch
from torch import nn

from .attention import FeedForward, MultiHeadAttention, SelfAttentionLayer
from .config import XFormerConfig

__all__ = ["ModalitySwitch", "CrossModalLayer", "XFormerBlock", "ConsistencyPair"]

#: (F_kp^MHA, F_kp^MLP) of the samples with images, for L_cons
ConsistencyPair = Tuple[torch.Tensor, torch.Tensor]


class ModalitySwitch(nn.Module):
    """MLP that imitates the cross-modal attention output of the keypoint branch."""

    def __init__(self, d_model: int, hidden: int):
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(d_model, hidden), nn.GELU(), nn.Linear(hidden, d_model))

    def forward(self, f_kp: torch.Tensor) -> torch.Tensor:
        return self.mlp(f_kp)


class _CrossImageSide(nn.Module):
    """Parts of a cross-modal layer that exist only with an image branch."""

    def __init__(self, cfg: XFormerConfig):
        super().__init__()
        d = cfg.d_model
        self.kp_attn = MultiHeadAttention(d, cfg.num_heads, cfg.dropout)   # Q_kp, K/V_img (eq. 2)
        self.img_attn = MultiHeadAttention(d, cfg.num_heads, cfg.dropout)  # Q_img, K/V_kp (eq. 1)
        self.img_norm1 = nn.LayerNorm(d)
        self.img_ffn = FeedForward(d, cfg.ffn_dim, cfg.dropout)
        self.img_norm2 = nn.LayerNorm(d)


class CrossModalLayer(nn.Module):
    def __init__(self, cfg: XFormerConfig, with_image: bool = True):
        super().__init__()
        d = cfg.d_model
        self.kp_switch = ModalitySwitch(d, cfg.switch_dim)
        self.kp_norm1 = nn.LayerNorm(d)
        self.kp_ffn = FeedForward(d, cfg.ffn_dim, cfg.dropout)
        self.kp_norm2 = nn.LayerNorm(d)
        self.drop = nn.Dropout(cfg.dropout)
        self.image_side = _CrossImageSide(cfg) if with_image else None

    def _kp_out(self, f_kp: torch.Tensor, mix: torch.Tensor) -> torch.Tensor:
        x = self.kp_norm1(f_kp + self.drop(mix))
        return self.kp_norm2(x + self.drop(self.kp_ffn(x)))

    def forward(
        self,
        f_kp: torch.Tensor,
        f_img: Optional[torch.Tensor] = None,
        img_index: Optional[torch.Tensor] = None,
        need_consistency: bool = False,
    ) -> Tuple[torch.Tensor, Optional[torch.Tensor], Optional[ConsistencyPair]]:
        if f_img is None:
            return self._kp_out(f_kp, self.kp_switch(f_kp)), f_img, None
        if self.image_side is None:
            raise RuntimeError("this layer was built without an image side")
        s = self.image_side
        kp_sub = f_kp if img_index is None else f_kp.index_select(0, img_index)
        kp_mha = s.kp_attn(kp_sub, f_img)     # eq. 2
        img_mha = s.img_attn(f_img, kp_sub)   # eq. 1
        x = s.img_norm1(f_img + self.drop(img_mha))
        f_img_out = s.img_norm2(x + self.drop(s.img_ffn(x)))

        cons = None
        if img_index is None:  # every sample has an image
            mix = kp_mha
            if need_consistency:
                cons = (kp_mha, self.kp_switch(f_kp))
        else:  # mixed batch: switch per sample
            mlp = self.kp_switch(f_kp)
            mix = mlp.index_copy(0, img_index, kp_mha)
            if need_consistency:
                cons = (kp_mha, mlp.index_select(0, img_index))
        return self._kp_out(f_kp, mix), f_img_out, cons


class XFormerBlock(nn.Module):
    def __init__(self, cfg: XFormerConfig, with_image: bool = True):
        super().__init__()

        def layers(n):
            return nn.ModuleList(
                [SelfAttentionLayer(cfg.d_model, cfg.num_heads, cfg.ffn_dim, cfg.dropout) for _ in range(n)]
            )

        self.kp_front = layers(cfg.n_front)
        self.cross = nn.ModuleList([CrossModalLayer(cfg, with_image) for _ in range(cfg.n_cross)])
        self.kp_back = layers(cfg.n_back)
        self.img_front = layers(cfg.n_front) if with_image else None
        self.img_back = layers(cfg.n_back) if with_image else None

    def forward(
        self,
        f_kp: torch.Tensor,
        f_img: Optional[torch.Tensor] = None,
        img_index: Optional[torch.Tensor] = None,
        need_consistency: bool = False,
        kp_context: Optional[torch.Tensor] = None,
        context_only: bool = False,
    ) -> Tuple[torch.Tensor, Optional[torch.Tensor], List[ConsistencyPair]]:
        """``kp_context``: keypoint tokens that the keypoint branch's self-attention layers read
        (as extra keys / values, or as the only ones with ``context_only``) but never update."""
        has_img = f_img is not None
        for layer in self.kp_front:
            f_kp = layer(f_kp, kp_context, context_only)
        if has_img:
            for layer in self.img_front:
                f_img = layer(f_img)
        cons: List[ConsistencyPair] = []
        for layer in self.cross:
            f_kp, f_img, c = layer(f_kp, f_img if has_img else None, img_index, need_consistency)
            if c is not None:
                cons.append(c)
        for layer in self.kp_back:
            f_kp = layer(f_kp, kp_context, context_only)
        if has_img:
            for layer in self.img_back:
                f_img = layer(f_img)
        return f_kp, f_img, cons
