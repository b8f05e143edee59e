"""SemGCN graph convolution: equals the written-out formula (Zhao et al. 2019), and so does its
inference form (kept adjacency, single samples in two products)."""
import torch
import torch.nn.functional as F

from train.model.gcn import SemGCN, SemGraphConv, adjacency_from_edges
from train.model.inference import fast_inference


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


def test_inference_form_matches_the_layers_at_every_batch_size():
    """The GCN's inference form keeps the normalised adjacency and runs a single sample in two
    products per layer: the batch equals the plain layers, each sample the batch."""
    conv, x = conv_and_input()
    gcn = SemGCN(3, 8, 1, conv.mask).eval()
    with torch.no_grad():
        for p in gcn.parameters():
            p.normal_()
        fast = fast_inference(gcn)
        batched = fast(x)
        torch.testing.assert_close(batched, gcn(x), atol=1e-5, rtol=1e-5)
        for i in range(x.shape[0]):
            torch.testing.assert_close(fast(x[i:i + 1]), batched[i:i + 1], atol=1e-5, rtol=1e-5)


def test_semgcn_single_sample_path_matches_the_layers():
    """The whole GCN at batch 1 in its inference form (its layers called as methods) equals the
    nested modules, also after a weight change (converted again) and with a norm swapped out."""
    torch.manual_seed(1)
    adj = adjacency_from_edges(6, torch.tensor([[0, 1], [1, 2], [2, 3], [3, 4], [1, 5]]))
    gcn = SemGCN(3, 16, 2, adj).eval()
    with torch.no_grad():
        for p in gcn.parameters():
            p.normal_()
    x = torch.randn(1, 6, 3)

    def check():
        with torch.no_grad():
            ref, got = gcn(x), fast_inference(gcn)(x)
        torch.testing.assert_close(got, ref, atol=1e-5, rtol=1e-5)
        return got

    first = check()
    with torch.no_grad():
        gcn.blocks[1].block2.conv.weight[0].mul_(-1.0)
        gcn.blocks[0].block1.norm.bias.add_(1.0)
    assert not torch.allclose(check(), first)
    gcn.blocks[0].block2.norm = torch.nn.Identity()  # as a module fuser would leave it
    check()
