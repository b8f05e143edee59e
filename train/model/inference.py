"""The fast CPU inference form of a built network: a conversion applied once, after loading.

``fast_inference(model)`` returns a network that computes what ``model`` computes in eval
mode (equal within float rounding), faster.  A batch-1 forward is bound by its number of
calls, and a module call costs a few microseconds on top of its operator's, so the
conversion

* folds each BatchNorm that follows a convolution or linear layer in a ``Sequential``
  into it (:func:`~train.model.conv_bn.fold_batchnorm`) and runs the folded convolutions on
  channels-last maps, a 1x1 one as a matrix product;
* turns leaf layers (``nn.Linear``, ``nn.LayerNorm``, activations, dropout) into the torch
  functions on their tensors, which the parent module calls in place of the layer;
* keeps what is constant for a trained network: the template tokens' coordinate
  embedding, the grid tokens' cell centres, the GCN's normalised adjacency, the three head
  layers fused into one product with the template residual in its bias;
* computes small attentions as two products and a softmax, and runs the GCN of a single
  sample in two products per layer.

``model`` itself is left as it is (it may go on training); the result shares its tensors and
is a snapshot of its weights: convert again after changing them, and convert after moving the
network to its device (``.to()`` does not reach the kept tensors).  Training, autograd,
tracing and export use the plain network.
"""
from __future__ import annotations

import copy
import functools
from typing import Callable, List, Optional, Union

import torch
from torch import nn
from torch.nn import functional as F

from .attention import DotProductAttention, FeedForward
from .conv_bn import fold_batchnorm, pointwise_conv, pointwise_conv_contiguous, to_channels_last
from .gcn import SemGCN, graph_conv
from .heads import BranchHead, positive_scale
from .mobilenetv3 import SqueezeExcitation
from .tokens import ImageTokenizer, TemplateTokens, grid_coordinates
from .xformer_block import ModalitySwitch

__all__ = ["fast_inference", "PRODUCT_ATTENTION_SCORES"]

#: scores of a call (batch x heads x queries x keys) up to which inference computes attention as
#: two products and a softmax: 0.09 against 0.10 ms for one sample of 78 x 127 tokens, 4 heads,
#: one thread, where the call count decides; above it the fused kernel wins, its score matrices
#: never written out whole (the small preset's 472 x 504 tokens: a forward 23.4-29.4 -> 18.5-21.9
#: ms; 32 samples of 78 x 127 tokens: 8.0 -> 3.1 ms an attention)
PRODUCT_ATTENTION_SCORES = 1 << 17

Step = Union[nn.Module, Callable]


def fast_inference(model: nn.Module) -> nn.Module:
    """The inference form of ``model`` (see the module docstring); ``model`` is not changed."""
    with torch.no_grad():
        fast = _convert(model)
    return fast if isinstance(fast, nn.Module) else _Function(fast)


def _convert(module: nn.Module) -> Step:
    """The inference form of one module: a module or a function of the same inputs."""
    rule = _RULES.get(type(module))
    if rule is not None:
        return rule(module)
    if isinstance(module, nn.Sequential) and type(module).forward is nn.Sequential.forward:
        return _Steps(_sequence(list(module._modules.values())))
    return _copy(module)


def _copy(module: nn.Module) -> nn.Module:
    """A shallow copy of ``module`` in eval mode with its children converted.  A child that became
    a function is set as an attribute of that name (the parent's ``self.child(x)`` calls it, no
    module call), or wrapped as a module in containers, which hold modules only."""
    new = copy.copy(module)
    state = vars(new)
    for key, value in state.items():  # own dicts (children, parameters, hooks): the original keeps its own
        if isinstance(value, (dict, set)):
            state[key] = copy.copy(value)
    new.training = False
    container = isinstance(module, (nn.Sequential, nn.ModuleList, nn.ModuleDict))
    for name, child in module._modules.items():
        if child is None:
            continue
        fast = _convert(child)
        if isinstance(fast, nn.Module):
            new._modules[name] = fast
        elif container:
            new._modules[name] = _Function(fast)
        else:
            del new._modules[name]
            state[name] = fast
    return new


class _Function(nn.Module):
    """A function where a module must stand (a container's child, the conversion's result)."""

    def __init__(self, fn: Callable):
        super().__init__()
        self.fn = fn
        self.training = False

    def forward(self, *args, **kwargs):
        return self.fn(*args, **kwargs)


class _Steps(nn.Module):
    """A ``Sequential``'s steps (functions or modules), run in order; iterable like the ``Sequential``."""

    def __init__(self, steps: List[Step]):
        super().__init__()
        self.steps = tuple(steps)
        for i, step in enumerate(self.steps):
            if isinstance(step, nn.Module):
                self.add_module(str(i), step)
        self.training = False

    def forward(self, x):
        for step in self.steps:
            x = step(x)
        return x

    def __iter__(self):
        return iter(self.steps)

    def __len__(self) -> int:
        return len(self.steps)

    def __getitem__(self, i):
        return self.steps[i]


def _sequence(children: List[nn.Module]) -> List[Step]:
    """The steps of a ``Sequential``: a layer and the BatchNorm after it as one folded step, each
    other child converted on its own."""
    steps: List[Step] = []
    i = 0
    while i < len(children):
        folded = _folded(children[i], children[i + 1]) if i + 1 < len(children) else None
        if folded is not None:
            steps.append(folded)
            i += 2
        else:
            steps.append(_convert(children[i]))
            i += 1
    return steps


def _detached(t: Optional[torch.Tensor]) -> Optional[torch.Tensor]:
    return None if t is None else t.detach()


def _folded(layer: nn.Module, bn: nn.Module) -> Optional[Callable]:
    """``bn(layer(x))`` as one layer, or None where it cannot be folded (a BatchNorm without running
    statistics, padding other than zeros, another pair of modules)."""
    if not (isinstance(bn, nn.modules.batchnorm._BatchNorm) and bn.track_running_stats
            and bn.running_mean is not None and type(layer) in (nn.Linear, nn.Conv2d, nn.ConvTranspose2d)):
        return None
    if type(layer) is nn.Linear:
        w, b = fold_batchnorm(layer.weight.detach(), _detached(layer.bias), bn)
        return functools.partial(F.linear, weight=w, bias=b)
    if layer.padding_mode != "zeros":
        return None
    transposed = type(layer) is nn.ConvTranspose2d
    w, b = fold_batchnorm(layer.weight.detach(), _detached(layer.bias), bn, transposed)
    if _is_pointwise(layer):
        wt = w.flatten(1).t().contiguous()
        return lambda x: pointwise_conv(to_channels_last(x), wt, b)
    w = to_channels_last(w)
    if transposed:
        args = (layer.stride, layer.padding, layer.output_padding, layer.groups, layer.dilation)
        return lambda x: F.conv_transpose2d(to_channels_last(x), w, b, *args)
    args = (layer.stride, layer.padding, layer.dilation, layer.groups)
    return lambda x: F.conv2d(to_channels_last(x), w, b, *args)


def _chain(sequential: nn.Sequential) -> Callable:
    """A ``Sequential`` that no parent iterates (the feed-forward layers) as one function of its
    steps, the identities (eval-mode dropout) left out."""
    steps = [step for step in _sequence(list(sequential._modules.values())) if step is not _identity]

    def run(x):
        for step in steps:
            x = step(x)
        return x
    return run


def _is_pointwise(conv: nn.Module) -> bool:
    return (type(conv) is nn.Conv2d and conv.kernel_size == (1, 1) and conv.stride == (1, 1)
            and conv.padding == (0, 0) and conv.dilation == (1, 1) and conv.groups == 1)


def _identity(x):
    return x


# --- leaf layers as functions -------------------------------------------------------------
def _linear(m: nn.Linear) -> Callable:
    return functools.partial(F.linear, weight=m.weight.detach(), bias=_detached(m.bias))


def _layer_norm(m: nn.LayerNorm) -> Callable:
    return functools.partial(F.layer_norm, normalized_shape=m.normalized_shape, weight=_detached(m.weight),
                             bias=_detached(m.bias), eps=m.eps)


def _conv(m: nn.Conv2d) -> Step:
    """A 1x1 convolution as one product with a contiguous (NCHW) result, for maps sliced by channel
    next (the keypoint decoder's head); any other convolution as it is."""
    if not _is_pointwise(m) or m.padding_mode != "zeros":
        return _copy(m)
    w = m.weight.detach().flatten(1)
    b = _detached(m.bias) if m.bias is not None else w.new_zeros(w.shape[0])
    return functools.partial(pointwise_conv_contiguous, weight=w, bias=b)


def _attention(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """:class:`~train.model.attention.DotProductAttention` without dropout: two products and a
    softmax up to ``PRODUCT_ATTENTION_SCORES`` scores, the fused kernel above."""
    if q.shape[0] * q.shape[1] * q.shape[2] * k.shape[2] <= PRODUCT_ATTENTION_SCORES:
        return torch.matmul(torch.matmul(q, k.transpose(-1, -2)).mul_(q.shape[-1] ** -0.5).softmax(-1), v)
    return F.scaled_dot_product_attention(q, k, v)


# --- constants of a trained network -------------------------------------------------------
class _KeptFor:
    """``fn(t)``, computed once and kept while the argument is the same tensor ``t`` (the network's
    template buffer), as an ordinary tensor even when first asked for under ``inference_mode``."""

    def __init__(self, fn: Callable[[torch.Tensor], object]):
        self.fn, self.key, self.value = fn, None, None

    def __call__(self, t: torch.Tensor):
        if t is not self.key:
            with torch.no_grad(), torch.inference_mode(False):
                self.value = self.fn(t)
            self.key = t
        return self.value


class _GridCoordinates(dict):
    """:func:`~train.model.tokens.grid_coordinates` kept per map size, dtype and device."""

    def __call__(self, h: int, w: int, like: torch.Tensor) -> torch.Tensor:
        key = (h, w, like.dtype, like.device)
        uv = self.get(key)
        if uv is None:
            with torch.inference_mode(False):
                uv = self[key] = grid_coordinates(h, w, like)
        return uv


def _image_tokenizer(m: ImageTokenizer) -> nn.Module:
    new = _copy(m)
    new.grid_coordinates = _GridCoordinates()
    return new


class _TemplateTokens:
    """:class:`~train.model.tokens.TemplateTokens` with the coordinate embedding kept."""

    def __init__(self, m: TemplateTokens):
        self.global_proj = _linear(m.global_proj)
        self.positions = _KeptFor(m.positions)

    def __call__(self, global_feat: torch.Tensor, template: torch.Tensor) -> torch.Tensor:
        return self.global_proj(global_feat)[:, None, :] + self.positions(template)[None]


class _FusedHead:
    """:class:`~train.model.heads.BranchHead` as one product ``tokens (J + Vc, d) @ (d, 9) + bias
    (J + Vc, 9)``: the bias holds the template residual, and the camera is the mean of its three
    columns (the mean of a linear map is the map of the mean).  One product and no additions,
    against three products and two additions."""

    def __init__(self, head: BranchHead):
        self.j, self.v = head.num_joints, head.num_coarse
        self.residual = head.template_residual
        self.fcs = [(fc.weight.detach(), fc.bias.detach()) for fc in (head.joint_fc, head.vertex_fc, head.cam_fc)]
        self.weights = _KeptFor(self._weights)

    def _weights(self, template: torch.Tensor):
        """(d, 9) weight [W_joint; W_vertex; W_cam]^T and the (J + Vc, 9) bias."""
        j, v = self.j, self.v
        (wj, bj), (wv, bv), (wc, bc) = self.fcs
        weight = torch.cat([wj, wv, wc], dim=0).t().contiguous()
        bias = weight.new_zeros(j + v, 9)
        bias[:j, :3] = bj
        bias[j:, 3:6] = bv
        bias[:, 6:] = bc
        if self.residual:
            bias[:j, :3] += template[:j]
            bias[j:, 3:6] += template[j:j + v]
        return weight, bias

    def __call__(self, tokens: torch.Tensor, template: torch.Tensor):
        j, v = self.j, self.v
        weight, bias = self.weights(template)
        t = tokens[:, :j + v]
        if t.shape[0] == 1:
            out = torch.addmm(bias, t[0], weight)[None]
        else:
            out = torch.baddbmm(bias, t, weight.expand(t.shape[0], -1, -1))
        return out[:, :j, :3], out[:, j:, 3:6], positive_scale(out[:, :, 6:].mean(dim=1))


class _GraphLayer:
    """One graph convolution + norm + ReLU of the SemGCN with its adjacency kept."""

    def __init__(self, block: nn.Module):
        conv = block.conv
        self.diag, self.nb, self.w = (t.detach() for t in conv.adjacency())
        self.bias = conv.bias.detach()
        self.norm = _convert(block.norm)
        # one sample: columns (j, self), (j, neighbour) of one (K, 2K) matrix; [W_self | W_nb]
        k = self.nb.shape[0]
        self.mix = torch.stack([torch.diag_embed(self.diag[:, 0, 0]), self.nb], dim=2).reshape(k, -1)
        self.w2 = torch.cat([conv.weight[0], conv.weight[1]], dim=1).detach()

    def batched(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.norm(graph_conv(x, self.diag, self.nb, self.w, self.bias)))

    def single(self, x: torch.Tensor) -> torch.Tensor:
        """One sample (K, C_in) -> (K, C_out) in two products: ``z = x [W_self | W_nb]`` viewed as the
        (2K, C_out) rows (j, self), (j, neighbour), then ``b + M z`` (the batched form makes four
        operator calls)."""
        z = torch.mm(x, self.w2).view(2 * x.shape[0], -1)
        return self.norm(torch.addmm(self.bias, self.mix, z)).relu_()


class _SemGCN:
    """:class:`~train.model.gcn.SemGCN` on kept adjacencies, its layers called as methods (the
    nested form makes 18 module calls); a single sample in the two-product form."""

    def __init__(self, gcn: SemGCN):
        self.input = _GraphLayer(gcn.input)
        self.pairs = [(_GraphLayer(res.block1), _GraphLayer(res.block2)) for res in gcn.blocks]

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[0] == 1:
            h = self.input.single(x[0])
            for a, b in self.pairs:
                h = h + b.single(a.single(h))
            return h[None]
        h = self.input.batched(x.transpose(0, 1).contiguous())
        for a, b in self.pairs:
            h = h + b.batched(a.batched(h))
        return h.transpose(0, 1)


class _SqueezeExcitation:
    """:class:`~train.model.mobilenetv3.SqueezeExcitation`'s 1x1 convolutions of the pooled (B, C)
    vector as products."""

    def __init__(self, m: SqueezeExcitation):
        self.w1, self.b1 = m.fc1.weight.detach().flatten(1), m.fc1.bias.detach()
        self.w2, self.b2 = m.fc2.weight.detach().flatten(1), m.fc2.bias.detach()

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        s = F.relu_(F.linear(x.mean(dim=(2, 3)), self.w1, self.b1))
        s = F.hardsigmoid(F.linear(s, self.w2, self.b2), inplace=True)
        return x * s[:, :, None, None]


_RULES = {
    nn.Linear: _linear,
    nn.LayerNorm: _layer_norm,
    nn.GELU: lambda m: functools.partial(F.gelu, approximate=m.approximate),
    nn.ReLU: lambda m: F.relu_ if m.inplace else F.relu,
    nn.Hardswish: lambda m: functools.partial(F.hardswish, inplace=m.inplace),
    nn.Dropout: lambda m: _identity,
    nn.Identity: lambda m: _identity,
    nn.Conv2d: _conv,
    DotProductAttention: lambda m: _attention,
    FeedForward: _chain,
    ModalitySwitch: lambda m: _chain(m.mlp),
    TemplateTokens: _TemplateTokens,
    ImageTokenizer: _image_tokenizer,
    BranchHead: _FusedHead,
    SemGCN: _SemGCN,
    SqueezeExcitation: _SqueezeExcitation,
}
