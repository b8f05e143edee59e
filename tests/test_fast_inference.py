"""The inference form of a network (:func:`train.model.inference.fast_inference`: leaf layers as
functions, BatchNorm folded, constants kept, the fused head, the single-sample GCN) gives what
the plain network gives in eval mode, for random weights, on whole networks and layer by layer;
the plain network itself is left as it is."""
import pytest
import torch
from torch import nn

from train.model import KeypointInference, XFormer, XFormerInference, get_config, synthetic_body_assets
from train.model.attention import FeedForward, MultiHeadAttention, SelfAttentionLayer
from train.model.config import XFormerConfig
from train.model.inference import fast_inference
from train.model.lifter import LifterConfig, MLPLifter
from train.model.tokens import ImageTokenizer, grid_coordinates
from train.model.xformer_block import CrossModalLayer
from train.tasks.hierarchy_cache import build_mesh_hierarchy

torch.set_num_threads(1)


def randomised(module, seed=0):
    """Every parameter and BatchNorm statistic drawn afresh (a fresh LayerNorm is the identity map
    and a fresh BatchNorm nearly so, which would hide a layer applied with the wrong tensors)."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in module.parameters():
            p.copy_(torch.randn(p.shape, generator=g) * 0.3)
        for m in module.modules():
            if isinstance(m, nn.modules.batchnorm._BatchNorm):
                m.running_mean.copy_(torch.randn(m.num_features, generator=g))
                m.running_var.copy_(torch.rand(m.num_features, generator=g) * 1.5 + 0.5)
    return module.eval()


def plain_and_fast(module, *args):
    """(outputs of the plain module in eval mode, outputs of its inference form), autograd off."""
    with torch.no_grad():
        return module(*args), fast_inference(module)(*args)


def flat(out):
    if isinstance(out, torch.Tensor):
        return [out.detach()]
    return [t for o in out if o is not None for t in flat(o)]


def assert_same(ref, got, atol=2e-5):
    ref, got = flat(ref), flat(got)
    assert len(ref) == len(got)
    for r, g in zip(ref, got):
        torch.testing.assert_close(g, r, atol=atol, rtol=1e-5)


CFG = XFormerConfig(d_model=16, num_heads=4)


@pytest.mark.parametrize("with_image", [False, True])
def test_cross_modal_layer(with_image):
    layer = randomised(CrossModalLayer(CFG, with_image=True))
    f_kp = torch.randn(2, 7, 16)
    f_img = torch.randn(2, 5, 16) if with_image else None
    assert_same(*plain_and_fast(layer, f_kp, f_img))
    layer.kp_norm1 = nn.Softsign()  # a layer the conversion does not know is called as it is
    assert_same(*plain_and_fast(layer, f_kp, f_img))


def test_attention_feed_forward_and_self_attention():
    x, ctx = torch.randn(3, 6, 16), torch.randn(3, 4, 16)
    assert_same(*plain_and_fast(randomised(MultiHeadAttention(16, 4)), x, ctx))
    # past the size where inference goes back to the fused kernel (2 x 4 heads x 130 x 140 scores)
    big, big_ctx = torch.randn(2, 130, 16), torch.randn(2, 140, 16)
    assert_same(*plain_and_fast(randomised(MultiHeadAttention(16, 4)), big, big_ctx))
    ffn = randomised(FeedForward(16, 32))
    assert_same(*plain_and_fast(ffn, x))
    ffn[1] = nn.GELU(approximate="tanh")
    assert_same(*plain_and_fast(ffn, x))
    sa = randomised(SelfAttentionLayer(16, 4, 32))
    assert_same(*plain_and_fast(sa, x))
    assert_same(*plain_and_fast(sa, x, ctx))


@pytest.fixture(scope="module")
def body():
    assets = synthetic_body_assets(642)
    return assets, build_mesh_hierarchy(assets.template_vertices, assets.faces, cache=False)


@pytest.mark.parametrize("batch", [1, 3])
def test_keypoint_network_and_its_inference_module(body, batch):
    assets, hier = body
    torch.manual_seed(0)
    net = randomised(XFormer(get_config("keypoint-only"), assets, hier))
    kp = torch.rand(batch, 17, 2) * 1.6 - 0.8
    conf = torch.rand(batch, 17)
    ref, got = plain_and_fast(net, None, kp, conf)
    assert_same([ref.joints, ref.vertices, ref.camera, ref.kp.vertices], [got.joints, got.vertices, got.camera,
                                                                          got.kp.vertices])
    for out in plain_and_fast(KeypointInference(net), kp, conf):  # the wrapper's outputs, plain and converted
        assert_same([ref.joints, ref.vertices, ref.camera], out)


@pytest.mark.parametrize("batch", [1, 2])
def test_image_network_and_its_inference_module(body, batch):
    assets, hier = body
    torch.manual_seed(0)
    net = randomised(XFormer(get_config("small"), assets, hier))
    images = torch.randn(batch, 3, 64, 64)
    ref, got = plain_and_fast(net, images, None, None, None, None, False)
    assert_same([ref.joints, ref.vertices, ref.camera, ref.keypoints, ref.heatmaps, ref.offsets],
                [got.joints, got.vertices, got.camera, got.keypoints, got.heatmaps, got.offsets], atol=1e-4)
    for out in plain_and_fast(XFormerInference(net), images):  # the wrapper's outputs, plain and converted
        assert_same([ref.joints, ref.vertices, ref.camera, ref.keypoints], out, atol=1e-4)


def test_mlp_lifter_with_its_batchnorms_folded():
    torch.manual_seed(0)
    lifter = randomised(MLPLifter(LifterConfig(width=64), 17, 24))
    kp, conf = torch.rand(5, 17, 2) * 1.6 - 0.8, torch.rand(5, 17)
    ref, got = plain_and_fast(lifter, kp, conf)
    assert_same(ref, got, atol=1e-4)
    fast = fast_inference(lifter)
    assert not any(isinstance(m, nn.BatchNorm1d) for m in fast.modules())  # folded into the linear layers


def test_the_plain_network_is_left_as_it_is_and_a_second_conversion_sees_new_weights(body):
    assets, hier = body
    net = randomised(XFormer(get_config("small"), assets, hier)).train()
    keys = {k: (v.shape, v.clone()) for k, v in net.state_dict().items()}
    modules = [(n, type(m)) for n, m in net.named_modules()]
    images = torch.randn(1, 3, 64, 64)
    before = fast_inference(net)
    assert net.training and [(n, type(m)) for n, m in net.named_modules()] == modules
    assert {k: v.shape for k, v in net.state_dict().items()} == {k: s for k, (s, _) in keys.items()}
    assert all(torch.equal(v, keys[k][1]) for k, v in net.state_dict().items())
    net.eval()
    with torch.no_grad():
        first = before(images, need_consistency=False).joints
        for head in (net.kp_head, net.img_head):  # what a training step would change
            head.joint_fc.bias.add_(0.5)
        ref = net(images, need_consistency=False).joints
        again = fast_inference(net)(images, need_consistency=False).joints
    assert not torch.allclose(ref, first, atol=1e-2)
    torch.testing.assert_close(again, ref, atol=1e-4, rtol=1e-5)


def test_grid_coordinates_kept_once_computed_serve_autograd_too():
    """The (u, v) cell centres: the inference form keeps them per map size, first computed under
    inference_mode (as `xformer predict` does), as ordinary tensors that autograd may read later."""
    like = torch.zeros(1, dtype=torch.float64)
    u = (torch.arange(4, dtype=torch.float64) + 0.5) / 4 * 2 - 1
    v = (torch.arange(3, dtype=torch.float64) + 0.5) / 3 * 2 - 1
    torch.testing.assert_close(grid_coordinates(3, 4, like),
                               torch.stack(torch.meshgrid(u, v, indexing="xy"), -1).reshape(12, 2))
    tok = randomised(ImageTokenizer(5, 8).double())
    fast = fast_inference(tok)
    feat, template = torch.randn(2, 5, 3, 4, dtype=torch.float64), torch.randn(6, 3, dtype=torch.float64)
    with torch.inference_mode():
        first = fast.grid_coordinates(3, 4, feat)
    assert not first.is_inference() and fast.grid_coordinates(3, 4, feat) is first
    feat.requires_grad_(True)
    fast(feat, template).square().sum().backward()
    assert feat.grad.abs().sum() > 0
    with torch.no_grad():
        torch.testing.assert_close(fast(feat, template), tok(feat, template))
