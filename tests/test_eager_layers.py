"""The eager inference path of the token side (eval mode, autograd off: leaf layers applied as
functions, the fused head, the single-sample GCN) gives what the
plain modules give with autograd on, for random weights, on whole networks and layer by layer."""
import pytest
import torch
from torch import nn

from train.model import KeypointInference, XFormer, XFormerInference, get_config, synthetic_body_assets
from train.model.attention import FeedForward, MultiHeadAttention, SelfAttentionLayer
from train.model.config import XFormerConfig
from train.model.xformer_block import CrossModalLayer
from train.tasks.hierarchy_cache import build_mesh_hierarchy

torch.set_num_threads(1)


def randomised(module, seed=0):
    """Every parameter drawn afresh (a fresh LayerNorm is the identity map, which would hide a
    norm applied with the wrong parameters)."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in module.parameters():
            p.copy_(torch.randn(p.shape, generator=g) * 0.3)
    return module.eval()


def plain_and_eager(module, *args):
    """(outputs with autograd on: the plain modules, outputs under no_grad: the eager path)."""
    ref = module(*args)
    with torch.no_grad():
        got = module(*args)
    return ref, got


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
    assert_same(*plain_and_eager(layer, f_kp, f_img))
    layer.kp_norm1 = nn.Identity()  # a module other than nn.LayerNorm is called as it is
    assert_same(*plain_and_eager(layer, f_kp, f_img))


def test_attention_feed_forward_and_self_attention():
    x, ctx = torch.randn(3, 6, 16), torch.randn(3, 4, 16)
    assert_same(*plain_and_eager(randomised(MultiHeadAttention(16, 4)), x, ctx))
    # past the size where inference goes back to the fused kernel (2 x 4 heads x 130 x 140 scores)
    big, big_ctx = torch.randn(2, 130, 16), torch.randn(2, 140, 16)
    assert_same(*plain_and_eager(randomised(MultiHeadAttention(16, 4)), big, big_ctx))
    ffn = randomised(FeedForward(16, 32))
    assert_same(*plain_and_eager(ffn, x))
    ffn[1] = nn.GELU(approximate="tanh")
    assert_same(*plain_and_eager(ffn, x))
    sa = randomised(SelfAttentionLayer(16, 4, 32))
    assert_same(*plain_and_eager(sa, x))
    assert_same(*plain_and_eager(sa, x, ctx))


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
    ref, got = plain_and_eager(net, None, kp, conf)
    assert_same([ref.joints, ref.vertices, ref.camera, ref.kp.vertices], [got.joints, got.vertices, got.camera,
                                                                          got.kp.vertices])
    with torch.no_grad():  # the eager path, full mesh only
        joints, vertices, camera = KeypointInference(net)(kp, conf)
    assert_same([ref.joints, ref.vertices, ref.camera], [joints, vertices, camera])


def test_image_network_inference_module(body):
    assets, hier = body
    torch.manual_seed(0)
    net = randomised(XFormer(get_config("small"), assets, hier))
    for m in net.modules():  # random BatchNorm statistics too
        if isinstance(m, nn.BatchNorm2d):
            m.running_mean.normal_()
            m.running_var.uniform_(0.5, 2.0)
    images = torch.randn(1, 3, 64, 64)
    ref = net(images, need_consistency=False)
    with torch.no_grad():
        got = XFormerInference(net)(images)
    assert_same([ref.joints, ref.vertices, ref.camera, ref.keypoints], got, atol=1e-4)


def test_grid_coordinates_kept_once_computed_serve_training_too():
    """The (u, v) cell centres: first computed under inference_mode (as `xformer predict` does),
    then read by a training step, which must be able to use them in a backward pass."""
    from train.model.tokens import _GRIDS, ImageTokenizer

    _GRIDS.clear()
    like = torch.zeros(1, dtype=torch.float64)
    with torch.inference_mode():
        first = ImageTokenizer.grid_coordinates(3, 4, like)
    assert not first.is_inference()
    u = (torch.arange(4, dtype=torch.float64) + 0.5) / 4 * 2 - 1
    v = (torch.arange(3, dtype=torch.float64) + 0.5) / 3 * 2 - 1
    torch.testing.assert_close(first, torch.stack(torch.meshgrid(u, v, indexing="xy"), -1).reshape(12, 2))
    assert ImageTokenizer.grid_coordinates(3, 4, like) is first
    tok = ImageTokenizer(5, 8).double().train()
    tok(torch.randn(2, 5, 3, 4, dtype=torch.float64, requires_grad=True), torch.randn(6, 3, dtype=torch.float64)
        ).square().sum().backward()
    assert tok.grid_proj.weight.grad.abs().sum() > 0
