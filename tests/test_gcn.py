"""SemGCN graph convolution: equals the written-out formula (Zhao et al. 2019) with and without
autograd, and the inference cache of its adjacency follows every change of the weights."""
import torch
import torch.nn.functional as F

from train.model.gcn import SemGraphConv, adjacency_from_edges


def written_out(conv, x):
    a = F.softmax(conv.edge_logits.masked_fill(~conv.mask, float("-inf")), dim=1)
    eye = torch.eye(a.shape[0])
    return (a * eye) @ (x @ conv.weight[0]) + (a * (1 - eye)) @ (x @ conv.weight[1]) + conv.bias


def apply(conv, x):
    """The layer on (B, K, C) features (it works node-major, on (K, B, C))."""
    return conv(x.transpose(0, 1).contiguous()).transpose(0, 1)


def conv_and_input():
    torch.manual_seed(0)
    conv = SemGraphConv(3, 8, adjacency_from_edges(5, torch.tensor([[0, 1], [1, 2], [2, 3], [1, 4]])))
    with torch.no_grad():
        conv.edge_logits.normal_()
        conv.bias.normal_()
    return conv, torch.randn(4, 5, 3)


def test_matches_formula_and_trains():
    conv, x = conv_and_input()
    torch.testing.assert_close(apply(conv, x), written_out(conv, x), atol=1e-6, rtol=1e-6)
    apply(conv, x).square().sum().backward()
    assert conv.edge_logits.grad[conv.mask].abs().sum() > 0  # the edge weights learn
    assert conv.edge_logits.grad[~conv.mask].abs().sum() == 0  # non-edges stay out


def test_inference_cache_follows_the_weights():
    conv, x = conv_and_input()
    with torch.no_grad():
        first = apply(conv, x)
        torch.testing.assert_close(apply(conv, x), first)  # from the cache
        conv.edge_logits.add_(torch.randn(5, 5))   # an optimiser step or a load_state_dict
        torch.testing.assert_close(apply(conv, x), written_out(conv, x), atol=1e-6, rtol=1e-6)
        conv.weight.mul_(1.5)
        torch.testing.assert_close(apply(conv, x), written_out(conv, x), atol=1e-6, rtol=1e-6)
        assert not torch.allclose(apply(conv, x), first)
        conv.load_state_dict({k: v.clone() for k, v in conv_and_input()[0].state_dict().items()})
        torch.testing.assert_close(apply(conv, x), first)
        conv.weight.data = torch.randn_like(conv.weight)  # a storage swap keeps the version
        torch.testing.assert_close(apply(conv, x), written_out(conv, x), atol=1e-6, rtol=1e-6)
        conv.weight.data.mul_(0.5)  # bypasses the version counter: .eval() drops the cache
        conv.eval()
        torch.testing.assert_close(apply(conv, x), written_out(conv, x), atol=1e-6, rtol=1e-6)
