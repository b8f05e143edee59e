"""The inference form of the convolution stack: BatchNorm folded, channels-last, 1x1 as products.

Each case compares the inference form (:func:`train.model.inference.fast_inference`) with the
plain modules in eval mode (or an independent float64 formula) on BatchNorms whose
statistics and affine parameters are random, so a wrong fold cannot hide behind
the identity statistics of a fresh network.
"""
from __future__ import annotations

import pytest
import torch
from torch import nn
from torch.nn import functional as F

from train.model import XFormer, XFormerInference, get_config, synthetic_body_assets
from train.model.conv_bn import ConvBNAct, fold_batchnorm, pointwise_conv, pointwise_conv_contiguous
from train.model.inference import fast_inference
from train.model.keypoint_decoder import KeypointDecoder
from train.model.mobilenetv3 import MobileNetV3
from train.tasks.hierarchy_cache import build_mesh_hierarchy

torch.set_num_threads(1)
CL = torch.channels_last


def randomize_batchnorms(module: nn.Module, seed: int = 0) -> nn.Module:
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for m in module.modules():
            if isinstance(m, nn.BatchNorm2d):
                c = m.num_features
                m.running_mean.copy_(torch.randn(c, generator=g) * 0.2)
                m.running_var.copy_(torch.rand(c, generator=g) * 1.5 + 0.25)
                m.weight.copy_(torch.rand(c, generator=g) + 0.5)
                m.bias.copy_(torch.randn(c, generator=g) * 0.1)
    return module


def plain(module, *args):
    """The plain modules' output in eval mode."""
    with torch.no_grad():
        return module.eval()(*args)


def fast(module, *args):
    """The output of ``module``'s inference form."""
    with torch.no_grad():
        return fast_inference(module)(*args)


def bn_reference(y: torch.Tensor, bn: nn.BatchNorm2d) -> torch.Tensor:
    """Eval-mode BatchNorm written out in float64."""
    s = (bn.weight.double() / torch.sqrt(bn.running_var.double() + bn.eps))[None, :, None, None]
    return (y.double() - bn.running_mean.double()[None, :, None, None]) * s + bn.bias.double()[None, :, None, None]


CONVS = {
    "pointwise": lambda: nn.Conv2d(12, 20, 1, bias=False),
    "pointwise+bias": lambda: nn.Conv2d(12, 20, 1, bias=True),
    "3x3 stride 2": lambda: nn.Conv2d(12, 20, 3, 2, 1, bias=False),
    "depthwise 5x5": lambda: nn.Conv2d(12, 12, 5, 1, 2, groups=12, bias=False),
    "1x1 stride 2": lambda: nn.Conv2d(12, 20, 1, 2, 0, bias=False),
    "transposed": lambda: nn.ConvTranspose2d(12, 20, 4, 2, 1, bias=False),
    "transposed+bias": lambda: nn.ConvTranspose2d(12, 20, 4, 2, 1, bias=True),
}


@pytest.mark.parametrize("kind", sorted(CONVS))
def test_folded_weights_equal_conv_then_batchnorm_in_float64(kind):
    torch.manual_seed(0)
    conv = CONVS[kind]().double()
    bn = randomize_batchnorms(nn.BatchNorm2d(conv.out_channels, eps=1e-3)).double().eval()
    x = torch.randn(2, 12, 9, 9, dtype=torch.float64)
    transposed = isinstance(conv, nn.ConvTranspose2d)
    w, b = fold_batchnorm(conv.weight, conv.bias, bn, transposed)
    op = F.conv_transpose2d if transposed else F.conv2d
    kw = {"groups": conv.groups} if not transposed else {}
    got = op(x, w, b, conv.stride, conv.padding, **kw)
    ref = bn_reference(conv(x), bn)
    assert torch.allclose(got, ref, atol=1e-12, rtol=1e-12)


def test_folded_linear_equals_linear_then_batchnorm_in_float64():
    torch.manual_seed(0)
    fc = nn.Linear(12, 20).double()
    bn = nn.BatchNorm1d(20).double().eval()
    with torch.no_grad():
        bn.running_mean.normal_()
        bn.running_var.uniform_(0.5, 2.0)
        bn.weight.uniform_(0.5, 1.5)
        bn.bias.normal_()
    x = torch.randn(5, 12, dtype=torch.float64)
    w, b = fold_batchnorm(fc.weight, fc.bias, bn)
    torch.testing.assert_close(F.linear(x, w, b), bn(fc(x)), atol=1e-12, rtol=1e-12)


@pytest.mark.parametrize("kind", sorted(CONVS))
@pytest.mark.parametrize("act", [None, nn.ReLU, nn.Hardswish])
def test_inference_path_matches_the_plain_modules(kind, act):
    torch.manual_seed(1)
    conv = CONVS[kind]()
    block = ConvBNAct(conv, nn.BatchNorm2d(conv.out_channels), act(inplace=True) if act else None)
    randomize_batchnorms(block).eval()
    x = torch.randn(3, 12, 10, 10)
    ref = plain(block, x)
    got = fast(block, x)
    assert got.is_contiguous(memory_format=CL)
    assert torch.allclose(got, ref, atol=1e-5, rtol=1e-5)
    # a channels-last input gives the same result
    assert torch.allclose(fast(block, x.contiguous(memory_format=CL)), ref, atol=1e-5, rtol=1e-5)


def test_a_conversion_is_a_snapshot_and_the_next_one_sees_the_changes():
    torch.manual_seed(2)
    block = randomize_batchnorms(ConvBNAct(nn.Conv2d(8, 8, 3, 1, 1, bias=False), nn.BatchNorm2d(8),
                                           nn.ReLU(inplace=True))).eval()
    x = torch.randn(2, 8, 6, 6)
    before = fast_inference(block)
    ref = plain(block, x)
    # a training step: BN statistics move in the forward, the weights in the optimiser step
    block.train()
    opt = torch.optim.SGD(block.parameters(), lr=0.1)
    block(x).square().mean().backward()
    opt.step()
    with torch.no_grad():
        assert torch.allclose(before(x), ref, atol=1e-5)  # folded from the weights as they were
    assert not torch.allclose(plain(block, x), ref, atol=1e-3)
    assert torch.allclose(fast(block, x), plain(block, x), atol=1e-5)


@pytest.mark.parametrize("swap", ["bn -> Identity", "bn without running statistics", "reflect padding"])
def test_blocks_that_cannot_be_folded_run_the_plain_modules(swap):
    torch.manual_seed(15)
    block = randomize_batchnorms(ConvBNAct(nn.Conv2d(8, 8, 3, 1, 1, bias=False), nn.BatchNorm2d(8),
                                           nn.ReLU(inplace=True))).eval()
    x = torch.randn(2, 8, 6, 6)
    if swap == "bn -> Identity":  # what a module fuser leaves behind
        block[1] = nn.Identity()
    elif swap == "bn without running statistics":
        block[1] = nn.BatchNorm2d(8, track_running_stats=False).eval()
    else:
        block = randomize_batchnorms(ConvBNAct(nn.Conv2d(8, 8, 3, 1, 1, bias=False, padding_mode="reflect"),
                                               nn.BatchNorm2d(8))).eval()
    assert torch.allclose(fast(block, x), plain(block, x), atol=1e-6)


def test_folded_weights_in_the_networks_dtype():
    block = randomize_batchnorms(ConvBNAct(nn.Conv2d(8, 8, 1, bias=False), nn.BatchNorm2d(8))).eval()
    x = torch.randn(2, 8, 6, 6)
    block.double()
    got = fast(block, x.double())
    assert got.dtype == torch.float64
    assert torch.allclose(got, plain(block, x.double()), atol=1e-12)


def test_tracing_sees_the_plain_modules():
    torch.manual_seed(3)
    block = ConvBNAct(nn.Conv2d(4, 6, 1, bias=False), nn.BatchNorm2d(6))
    x = torch.randn(2, 4, 5, 5) + 3.0
    with torch.no_grad():  # training mode without autograd still updates the running statistics
        block.train()(x)
    assert float(block[1].running_mean.abs().max()) > 0
    block.eval()
    with torch.no_grad():
        traced = torch.jit.trace(block, (x,), check_trace=False)
    assert "batch_norm" in str(traced.inlined_graph)


def test_pointwise_products_equal_conv2d():
    torch.manual_seed(4)
    x = torch.randn(2, 7, 5, 6).contiguous(memory_format=CL)
    w, b = torch.randn(9, 7), torch.randn(9)
    ref = F.conv2d(x.contiguous(), w[:, :, None, None], b)
    a = pointwise_conv(x, w.t().contiguous(), b)
    c = pointwise_conv_contiguous(x, w, b)
    assert a.is_contiguous(memory_format=CL) and c.is_contiguous()
    assert torch.allclose(a, ref, atol=1e-5) and torch.allclose(c, ref, atol=1e-5)


def test_backbone_and_decoder_inference_match_the_plain_network():
    net = randomize_batchnorms(MobileNetV3("small"), seed=6).eval()
    dec = randomize_batchnorms(KeypointDecoder(net.out_channels, 17), seed=7).eval()
    with torch.no_grad():  # a head whose offsets are not all saturated by the tanh
        dec.head.weight.normal_(std=0.05)
    x = torch.randn(2, 3, 96, 96)
    ref_f = plain(net, x)
    got_f = fast(net, x)
    assert all(g.is_contiguous(memory_format=CL) for g in got_f)
    for r, g in zip(ref_f, got_f):
        assert torch.allclose(g, r, atol=1e-4, rtol=1e-4)
    ref_h, ref_o = plain(dec, ref_f)
    got_h, got_o = fast(dec, got_f)
    assert torch.allclose(got_h, ref_h, atol=1e-4, rtol=1e-4)
    assert torch.allclose(got_o, ref_o, atol=1e-4, rtol=1e-4)


def test_fused_mesh_upsampled_once_equals_the_fused_branch_meshes():
    assets = synthetic_body_assets(642)
    hier = build_mesh_hierarchy(assets.template_vertices, assets.faces, cache=False)
    torch.manual_seed(8)
    model = XFormer(get_config("small"), assets, hier)
    randomize_batchnorms(model, seed=9).eval()
    with torch.no_grad():  # heads that move the mesh away from the template
        for head in (model.kp_head, model.img_head):
            head.vertex_fc.weight.normal_(std=0.05)
    x = torch.randn(3, 3, 64, 64)
    kp = torch.rand(3, 17, 2) * 1.6 - 0.8
    has = torch.tensor([True, False, True])
    with torch.no_grad():
        for images, has_image in ((x, None), (x[has], has)):
            both = model(images, kp, has_image=has_image, need_consistency=False)
            once = model(images, kp, has_image=has_image, need_consistency=False, branch_meshes=False)
            assert once.kp.vertices[0] is None and once.img.vertices[0] is None
            assert torch.allclose(once.vertices, both.vertices, atol=1e-5)
            assert torch.equal(once.joints, both.joints)
        # without images the keypoint branch's own full mesh is the fused one
        alone = model(keypoints=kp, need_consistency=False, branch_meshes=False)
        assert alone.kp.vertices[0] is not None and torch.equal(alone.vertices, alone.kp.vertices[0])
        assert torch.allclose(XFormerInference(model)(x)[1], model(x, need_consistency=False).vertices, atol=1e-5)


def test_channels_last_training_computes_what_the_default_layout_does():
    torch.manual_seed(10)
    net = MobileNetV3("small")
    x = torch.randn(2, 3, 64, 64)
    results = []
    for cl in (True, False):
        torch.manual_seed(11)
        m = MobileNetV3("small", channels_last=cl)
        m.load_state_dict(net.state_dict())
        m.train()
        feats = m(x)
        assert feats[0].is_contiguous(memory_format=CL) == cl
        sum(f.square().mean() for f in feats).backward()
        grads = [p.grad.clone() for p in m.parameters()]
        stats = [b.running_var.clone() for b in m.modules() if isinstance(b, nn.BatchNorm2d)]
        results.append(([f.detach() for f in feats], grads, stats))
    (fa, ga, sa), (fb, gb, sb) = results
    assert all(torch.allclose(a, b, atol=1e-4, rtol=1e-4) for a, b in zip(fa, fb))
    assert all(torch.allclose(a, b, atol=1e-5, rtol=1e-3) for a, b in zip(ga, gb))
    assert all(torch.allclose(a, b, atol=1e-5, rtol=1e-4) for a, b in zip(sa, sb))


def test_mixed_batch_without_the_full_mesh():
    """Training steps that read only the coarse levels skip the full mesh, also in mixed batches."""
    assets = synthetic_body_assets(642)
    hier = build_mesh_hierarchy(assets.template_vertices, assets.faces, cache=False)
    torch.manual_seed(12)
    model = XFormer(get_config("small"), assets, hier).train()
    x = torch.randn(2, 3, 64, 64)
    kp = torch.rand(3, 17, 2) * 1.6 - 0.8
    has = torch.tensor([True, False, True])
    out = model(x, kp, has_image=has, full_mesh=False)
    assert out.vertices is None and out.img.vertices[0] is None
    assert torch.equal(out.img.vertices[1][1], torch.zeros_like(out.img.vertices[1][1]))  # the row without image
    full = model.eval()(x, kp, has_image=has, need_consistency=False)
    with torch.no_grad():
        again = model(x, kp, has_image=has, need_consistency=False, full_mesh=False)
    assert torch.allclose(again.kp.vertices[1], full.kp.vertices[1].detach(), atol=1e-5)


def test_image_side_gradients_match_their_weights_layout():
    """DDP's gradient buckets follow the weights' strides; channels-last maps give channels-last
    weight gradients, so the image side's weights are channels-last too."""
    assets = synthetic_body_assets(642)
    hier = build_mesh_hierarchy(assets.template_vertices, assets.faces, cache=False)
    torch.manual_seed(14)
    model = XFormer(get_config("small"), assets, hier).train()
    out = model(torch.randn(2, 3, 64, 64), torch.rand(2, 17, 2) * 1.6 - 0.8)
    (out.joints.square().mean() + out.heatmaps.square().mean() + out.offsets.square().mean()).backward()
    grads = [(n, p) for n, p in model.named_parameters() if p.grad is not None]
    assert any(n.startswith("backbone.") for n, _ in grads) and any(n.startswith("keypoint_decoder.") for n, _ in grads)
    mismatched = [n for n, p in grads if p.grad.stride() != p.stride()]
    assert mismatched == []
