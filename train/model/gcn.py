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

__all__ = ["SemGraphConv", "SemGCN", "adjacency_from_edges"]


def adjacency_from_edges(num_nodes: int, edges: torch.Tensor) -> torch.Tensor:
    """Symmetric boolean adjacency with self-loops."""
    adj = torch.eye(num_nodes, dtype=torch.bool)
    if edges.numel():
        e = edges.long()
        adj[e[:, 0], e[:, 1]] = True
        adj[e[:, 1], e[:, 0]] = True
    return adj


class SemGraphConv(nn.Module):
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

    def adjacency(self):
        """(self weights (K, 1, 1), neighbour matrix (K, K)) of the softmax-normalised adjacency and
        the (2 C_in, C_out) weight matrix [W_self; W_nb] (constants of a trained network)."""
        a = F.softmax(self.edge_logits.masked_fill(~self.mask, float("-inf")), dim=1)
        return torch.diagonal(a)[:, None, None], a * (1.0 - self.eye), self.weight.reshape(-1, self.weight.shape[2])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Node-major features (K, B, C_in) -> (K, B, C_out).

        ``[diag(a) x, (a off the diagonal) x] @ [W_self; W_nb] + b``: with the nodes first, the
        neighbour sum is one (K, K) @ (K, B C_in) product and the weights one (K B, 2 C_in) @
        (2 C_in, C_out) product, whatever the batch: the keypoint_mocap GCN took 0.75x the time of
        per-sample products at batch 1 and 0.69x at batch 128 (1 thread).
        """
        return graph_conv(x, *self.adjacency(), self.bias)


def graph_conv(x: torch.Tensor, diag: torch.Tensor, nb: torch.Tensor, w: torch.Tensor, bias: torch.Tensor
               ) -> torch.Tensor:
    """:meth:`SemGraphConv.forward` on the terms of :meth:`SemGraphConv.adjacency`."""
    k, b, c = x.shape
    y = torch.cat([diag * x, (nb @ x.reshape(k, b * c)).view(k, b, c)], dim=-1)
    return torch.addmm(bias, y.view(k * b, 2 * c), w).view(k, b, -1)


class _GConvBlock(nn.Module):
    def __init__(self, cin: int, cout: int, adjacency: torch.Tensor):
        super().__init__()
        self.conv = SemGraphConv(cin, cout, adjacency)
        self.norm = nn.LayerNorm(cout)

    def forward(self, x):
        return F.relu(self.norm(self.conv(x)))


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
        return self.blocks(self.input(x.transpose(0, 1).contiguous())).transpose(0, 1)
