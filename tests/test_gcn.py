"""SemGCN graph convolution: equals the written-out formula (Zhao et al. 2019) with and without
autograd, and the inference cache of its adjacency follows every change of the weights."""
import torch
import torch.nn.functional as F

from train.model.gcn import SemGCN, SemGraphConv, adjacency_from_edges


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


def test_single_sample_inference_path_matches_formula_and_follows_the_weights():
    """Eval mode without autograd, batch 1, runs the two-product form: each sample equals the
    formula and the batched form, and a weight change after a cached call is seen."""
    conv, x = conv_and_input()
    conv.eval()
    with torch.no_grad():
        batched = apply(conv, x)
        torch.testing.assert_close(batched, written_out(conv, x), atol=1e-6, rtol=1e-6)
        for i in range(x.shape[0]):
            torch.testing.assert_close(apply(conv, x[i:i + 1]), batched[i:i + 1], atol=1e-6, rtol=1e-6)
        conv.weight[1].mul_(-2.0)             # the neighbour weights only
        conv.edge_logits[1, 2] += 3.0         # and one edge
        torch.testing.assert_close(apply(conv, x[:1]), written_out(conv, x[:1]), atol=1e-6, rtol=1e-6)
        conv.bias.add_(1.0)
        torch.testing.assert_close(apply(conv, x[:1]), written_out(conv, x[:1]), atol=1e-6, rtol=1e-6)


def test_semgcn_single_sample_path_matches_the_layers():
    """The whole GCN at batch 1 in eval mode without autograd (its layers called as methods) equals
    the nested modules with autograd on, also after a weight change and with a norm swapped out."""
    torch.manual_seed(1)
    adj = adjacency_from_edges(6, torch.tensor([[0, 1], [1, 2], [2, 3], [3, 4], [1, 5]]))
    gcn = SemGCN(3, 16, 2, adj).eval()
    with torch.no_grad():
        for p in gcn.parameters():
            p.normal_()
    x = torch.randn(1, 6, 3)

    def check():
        ref = gcn(x).detach()  # autograd on: the nested modules
        with torch.no_grad():
            got = gcn(x)
        torch.testing.assert_close(got, ref, atol=1e-5, rtol=1e-5)
        return got

    first = check()
    with torch.no_grad():
        gcn.blocks[1].block2.conv.weight[0].mul_(-1.0)
        gcn.blocks[0].block1.norm.bias.add_(1.0)
    assert not torch.allclose(check(), first)
    gcn.blocks[0].block2.norm = torch.nn.Identity()  # as a module fuser would leave it
    check()
