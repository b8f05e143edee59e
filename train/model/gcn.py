"""SemGCN-style graph convolution over the keypoint skeleton (Zhao et al. 2019).

Each layer has separate weights for a node itself and for its neighbours, and
learnable edge weights softmax-normalised over the adjacency (self-loops
included).  Deviation from SemGCN: LayerNorm instead of BatchNorm (batches mix
MoCap and image keypoints; see docs/model.md).
"""
from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

from .eager import InferenceCache, apply_layer_norm, eager_inference, tensor_state

__all__ = ["SemGraphConv", "SemGCN", "adjacency_from_edges"]


def adjacency_from_edges(num_nodes: int, edges: torch.Tensor) -> torch.Tensor:
    """Symmetric boolean adjacency with self-loops."""
    adj = torch.eye(num_nodes, dtype=torch.bool)
    if edges.numel():
        e = edges.long()
        adj[e[:, 0], e[:, 1]] = True
        adj[e[:, 1], e[:, 0]] = True
    return adj


class SemGraphConv(InferenceCache, nn.Module):
    def __init__(self, in_features: int, out_features: int, adjacency: torch.Tensor):
        super().__init__()
        k = adjacency.shape[0]
        self.weight = nn.Parameter(torch.empty(2, in_features, out_features))
        nn.init.xavier_uniform_(self.weight, gain=math.sqrt(2.0))
        # one logit per (i, j); only entries of the adjacency are used
        self.edge_logits = nn.Parameter(torch.ones(k, k))
        self.bias = nn.Parameter(torch.zeros(out_features))
        self.register_buffer("mask", adjacency.clone().bool(), persistent=False)
        self.register_buffer("eye", torch.eye(k), persistent=False)

    def _adjacency(self):
        """(self weights (K, 1, 1), neighbour matrix (K, K)) of the softmax-normalised adjacency and
        the (2 C_in, C_out) weight matrix [W_self; W_nb]; without autograd also the pair of
        :meth:`forward_single`.

        Without autograd (inference) they are cached until the edge logits or the weights change:
        they are constants of a trained model, and recomputing them was a third of a batch-1 GCN call.
        """
        return self._cached(tensor_state((self.edge_logits, self.weight)), self._compute_adjacency)

    def _compute_adjacency(self):
        a = F.softmax(self.edge_logits.masked_fill(~self.mask, float("-inf")), dim=1)
        diag, nb = torch.diagonal(a), a * (1.0 - self.eye)
        w = self.weight.reshape(-1, self.weight.shape[2])
        if torch.is_grad_enabled():
            return diag[:, None, None], nb, w
        # for forward_single: columns (j, self), (j, neighbour) of one (K, 2K) matrix; [W_self | W_nb]
        mix = torch.stack([torch.diag_embed(diag), nb], dim=2).reshape(a.shape[0], -1)
        return diag[:, None, None], nb, w, mix, torch.cat([self.weight[0], self.weight[1]], dim=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Node-major features (K, B, C_in) -> (K, B, C_out).

        ``[diag(a) x, (a off the diagonal) x] @ [W_self; W_nb] + b``: with the nodes first, the
        neighbour sum is one (K, K) @ (K, B C_in) product and the weights one (K B, 2 C_in) @
        (2 C_in, C_out) product, whatever the batch: the keypoint_mocap GCN took 0.75x the time of
        per-sample products at batch 1 and 0.69x at batch 128 (1 thread).
        """
        k, b, c = x.shape
        if b == 1 and eager_inference(self):
            return self.forward_single(x.reshape(k, c)).view(k, 1, -1)
        diag, nb, w = self._adjacency()[:3]
        y = torch.cat([diag * x, (nb @ x.reshape(k, b * c)).view(k, b, c)], dim=-1)
        return torch.addmm(self.bias, y.view(k * b, 2 * c), w).view(k, b, -1)

    def forward_single(self, x: torch.Tensor) -> torch.Tensor:
        """One sample (K, C_in) -> (K, C_out), for eager inference, in two products: ``z = x [W_self |
        W_nb]`` viewed as the (2K, C_out) rows (j, self), (j, neighbour), then ``b + M z`` with M the
        adjacency's diagonal and off-diagonal parts interleaved (the batched form makes four
        operator calls, and a batch-1 call costs its number of calls)."""
        mix, w2 = self._adjacency()[3:]
        z = torch.mm(x, w2).view(2 * x.shape[0], -1)
        return torch.addmm(self._parameters["bias"], mix, z)


class _GConvBlock(nn.Module):
    def __init__(self, cin: int, cout: int, adjacency: torch.Tensor):
        super().__init__()
        self.conv = SemGraphConv(cin, cout, adjacency)
        self.norm = nn.LayerNorm(cout)

    def forward(self, x):
        return F.relu(self.norm(self.conv(x)))

    def forward_single(self, x: torch.Tensor) -> torch.Tensor:
        """One sample (K, C_in) -> (K, C_out) without the module calls of :meth:`forward` (eager inference)."""
        return apply_layer_norm(self._modules["norm"], self._modules["conv"].forward_single(x), True).relu_()


class _ResBlock(nn.Module):
    def __init__(self, c: int, adjacency: torch.Tensor):
        super().__init__()
        self.block1 = _GConvBlock(c, c, adjacency)
        self.block2 = _GConvBlock(c, c, adjacency)

    def forward(self, x):
        return x + self.block2(self.block1(x))


class SemGCN(nn.Module):
    """Input graph conv + ``num_blocks`` residual blocks: (B, K, C_in) -> (B, K, hidden) keypoint
    features (a node-major view; its layers work on (K, B, C))."""

    def __init__(self, in_features: int, hidden: int, num_blocks: int, adjacency: torch.Tensor):
        super().__init__()
        self.input = _GConvBlock(in_features, hidden, adjacency)
        self.blocks = nn.Sequential(*[_ResBlock(hidden, adjacency) for _ in range(num_blocks)])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[0] == 1 and eager_inference(self):
            return self._forward_single(x[0])[None]
        return self.blocks(self.input(x.transpose(0, 1).contiguous())).transpose(0, 1)

    def _forward_single(self, x: torch.Tensor) -> torch.Tensor:
        """One sample (K, C_in) -> (K, hidden): the same layers in the same order, called as methods
        (a batch-1 forward is bound by calls, and the nested form makes 18 module calls)."""
        h = self._modules["input"].forward_single(x)
        for res in self._modules["blocks"]._modules.values():
            m = res._modules
            h = h + m["block2"].forward_single(m["block1"].forward_single(h))
        return h
