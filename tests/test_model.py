"""The XFormer network (train/model): shapes, gradients per data type, modality switch,
keypoint-only <-> full transfer, backbone format, heatmap decoding, overfitting."""
import dataclasses
from pathlib import Path

import pytest
import torch

from train.model import (
    BodyAssets,
    KeypointInference,
    MobileNetV3,
    XFormer,
    XFormerConfig,
    XFormerInference,
    get_config,
    keypoint_only,
    keypoint_state_dict,
    large,
    load_keypoint_state_dict,
    load_torchvision_state_dict,
    small,
    synthetic_body_assets,
)
from train.model.gcn import SemGraphConv, adjacency_from_edges
from train.model.heads import BranchHead, MeshUpsampler, project_weak_perspective
from train.model.heatmaps import decode_heatmaps, encode_heatmaps
from train.model.inference import fast_inference
from train.model.losses import LossWeights, Targets, XFormerLoss
from train.model.transfer import is_image_key
from train.tasks.hierarchy_cache import build_mesh_hierarchy

torch.set_num_threads(1)
DATA = Path(__file__).resolve().parents[1] / "smpl_layer" / "data"
IMG = 64  # image side for most tests (224 only where the resolution matters)


@pytest.fixture(scope="module")
def assets():
    return synthetic_body_assets(642)


@pytest.fixture(scope="module")
def hier(assets):
    return build_mesh_hierarchy(assets.template_vertices, assets.faces, cache=False)


def make(cfg, assets, hier, seed=0):
    torch.manual_seed(seed)
    return XFormer(cfg, assets, hier)


def rand_kp(b, k=17, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(b, k, 2, generator=g) * 1.6 - 0.8


def consistent_targets(assets, hier, b, seed=0):
    """Bodies rotated in the image plane and scaled, with their exact 2D keypoints."""
    g = torch.Generator().manual_seed(seed)
    ang = torch.rand(b, generator=g) - 0.5
    c, s = torch.cos(ang), torch.sin(ang)
    r = torch.zeros(b, 3, 3)
    r[:, 0, 0], r[:, 0, 1], r[:, 1, 0], r[:, 1, 1], r[:, 2, 2] = c, -s, s, c, 1
    v = torch.einsum("bij,vj->bvi", r, assets.template_vertices) * (1 + 0.1 * torch.rand(b, 1, 1, generator=g))
    v = hier.upsample(hier.downsample(v, 2), 2)  # representable by the coarse mesh
    j = torch.einsum("jv,bvc->bjc", assets.joint_regressor, v)
    k3 = torch.einsum("kv,bvc->bkc", assets.keypoint_regressor, v)
    kp = project_weak_perspective(k3, torch.tensor([[0.9, 0.0, 0.0]]).expand(b, 3))
    t = Targets(keypoints2d=kp, keypoints2d_vis=torch.ones(b, kp.shape[1]), joints3d=j, vertices=v)
    return kp, t


# --- configurations ---------------------------------------------------------------------
def test_config_presets_match_paper():
    s, lg, k = small(), large(), get_config("keypoint-only")
    assert (s.n_front, s.n_cross, s.n_back, s.n_blocks) == (0, 1, 0, 1)
    assert (lg.n_front, lg.n_cross, lg.n_back, lg.n_blocks) == (1, 1, 2, 3)
    assert s.backbone == "mobilenet_v3_small" and s.fusion_lambda == 0.5
    assert not k.use_image and dataclasses.replace(k, use_image=True) == s
    assert get_config("keypoint-only-large") == keypoint_only(large())
    assert XFormerConfig.from_dict(lg.to_dict()) == lg
    with pytest.raises(KeyError):
        get_config("medium")
    with pytest.raises(ValueError):
        small(d_model=130, num_heads=4)
    with pytest.raises(ValueError):
        small(n_cross=0)


# --- shapes -------------------------------------------------------------------------------
def test_shapes_small_at_224(assets, hier):
    m = make(small(), assets, hier).eval()
    with torch.no_grad():
        out = m(torch.randn(2, 3, 224, 224))
    j, v, k = assets.num_joints, assets.num_vertices, assets.num_keypoints
    assert out.joints.shape == (2, j, 3) and out.vertices.shape == (2, v, 3) and out.camera.shape == (2, 3)
    assert [t.shape[1] for t in out.kp.vertices] == list(hier.sizes)
    assert [t.shape[1] for t in out.img.vertices] == list(hier.sizes)
    assert out.heatmaps.shape == (2, k, 56, 56) and out.offsets.shape == (2, k, 2, 56, 56)
    assert out.keypoints.shape == (2, k, 2) and out.keypoints.abs().max() <= 1.0
    assert out.offsets.abs().max() <= 2.0
    assert (out.camera[:, 0] > 0).all() and (out.kp.camera[:, 0] > 0).all()
    assert out.consistency == []  # eval mode: no L_cons pairs unless asked


@pytest.mark.parametrize("name", ["large", "keypoint-only", "keypoint-only-large"])
def test_shapes_other_configs(assets, hier, name):
    m = make(get_config(name), assets, hier)
    kp = rand_kp(3)
    has = torch.tensor([True, False, True])
    images = torch.randn(3, 3, IMG, IMG) if m.cfg.use_image else None
    out = m(images, keypoints=kp, has_image=has if images is not None else None)
    assert out.joints.shape == (3, assets.num_joints, 3)
    assert out.vertices.shape == (3, assets.num_vertices, 3)
    if m.cfg.use_image:
        assert len(out.consistency) == m.cfg.n_blocks * m.cfg.n_cross
        mha, mlp = out.consistency[0]
        assert mha.shape == mlp.shape and mha.shape[0] == 2  # rows with an image only
        assert out.heatmaps.shape == (3, assets.num_keypoints, IMG // 4, IMG // 4)
        assert out.img.joints[1].abs().max() == 0  # no image: image branch rows are zero
    else:
        assert out.img is None and out.heatmaps is None
    assert (out.camera[:, 0] > 0).all()


def test_camera_scale_starts_at_init(assets, hier):
    m = make(small(cam_scale_init=0.7), assets, hier)
    out = m(keypoints=rand_kp(2))
    assert torch.allclose(out.kp.camera[:, 0], torch.full((2,), 0.7), atol=0.02)


@pytest.mark.parametrize("residual", [True, False])
@pytest.mark.parametrize("batch", [1, 3])
def test_branch_head_inference_product_matches_its_layers(residual, batch):
    """The head's inference form is one fused product: it equals the three layers for random
    weights, and a template other than the one it kept the product for."""
    torch.manual_seed(0)
    head = BranchHead(16, 5, 7, template_residual=residual)
    with torch.no_grad():
        for p in head.parameters():
            p.normal_()
    tokens, template = torch.randn(batch, 14, 16), torch.randn(12, 3)  # two extra tokens the head skips
    fast = fast_inference(head.eval())
    for step in range(2):
        with torch.no_grad():
            ref, got = head(tokens, template), fast(tokens, template)
        for r, g in zip(ref, got):
            torch.testing.assert_close(g, r, atol=1e-5, rtol=1e-5)
        assert got[0].shape == (batch, 5, 3) and got[1].shape == (batch, 7, 3) and got[2].shape == (batch, 3)
        template = template + 1.0


def test_float64_forward(assets, hier):
    m = make(small(), assets, hier).double().eval()
    with torch.no_grad():
        out = m(torch.randn(1, 3, IMG, IMG, dtype=torch.float64))
    assert out.vertices.dtype == torch.float64 and torch.isfinite(out.vertices).all()


# --- gradients per data type ----------------------------------------------------------------
def _grads(model):
    return {n: (p.grad is not None and bool(p.grad.abs().sum() > 0)) for n, p in model.named_parameters()}


def _switch(name):
    return ".kp_switch." in name


@pytest.mark.parametrize("cfg", [small(), small(n_front=1, d_model=32, num_heads=2)], ids=["small", "with-self-attn"])
def test_mocap_batch_trains_keypoint_side_only(assets, hier, cfg):
    m = make(cfg, assets, hier).train()
    loss = XFormerLoss.from_assets(assets, hier)
    kp, t = consistent_targets(assets, hier, 3)
    out = m(keypoints=kp, has_image=torch.zeros(3, dtype=torch.bool))
    total, terms = loss(out, t)
    total.backward()
    g = _grads(m)
    image_side = [n for n in g if is_image_key(n)]
    assert image_side and not any(g[n] for n in image_side)  # backbone, decoder, image branch untouched
    assert all(m.get_parameter(n).grad is None for n in image_side)
    missing = [n for n in g if not is_image_key(n) and not g[n]]
    if cfg.n_front + cfg.n_back == 0:
        # without self-attention nothing reads the K keypoint tokens of an image-less sample
        # (they only serve as keys/values of the image branch): their projection idles
        assert sorted(missing) == ["keypoint_branch.keypoint_proj.bias", "keypoint_branch.keypoint_proj.weight"]
    else:
        assert not missing, missing  # every keypoint-side parameter (switch MLP included) learns
    assert float(terms["map/heatmap"].detach()) == 0 and float(terms["cons"].detach()) == 0


def test_image_batch_trains_everything_and_switch_via_consistency(assets, hier):
    loss = XFormerLoss.from_assets(assets, hier)
    kp, t = consistent_targets(assets, hier, 2)
    images = torch.randn(2, 3, IMG, IMG)
    m = make(small(), assets, hier).train()
    total, terms = loss(m(images, keypoints=kp), t)
    total.backward()
    g = _grads(m)
    assert all(g.values()), [n for n, ok in g.items() if not ok]
    assert float(terms["cons"]) > 0
    # the switch MLP is trained by L_cons alone on image batches
    m = make(small(), assets, hier).train()
    no_cons = XFormerLoss.from_assets(assets, hier, LossWeights(consistency=0.0))
    no_cons(m(images, keypoints=kp), t)[0].backward()
    g = _grads(m)
    assert not any(g[n] for n in g if _switch(n))
    assert all(g[n] for n in g if not _switch(n))
    # ... and L_cons reaches both sides: the switch and the cross-modal attention
    m = make(small(), assets, hier).train()
    loss.consistency_term(m(images, keypoints=kp)).backward()
    g = _grads(m)
    assert all(g[n] for n in g if _switch(n))
    assert any(g[n] for n in g if ".image_side.kp_attn." in n) and any(g[n] for n in g if n.startswith("backbone."))


# --- modality switch per sample ----------------------------------------------------------------
def test_switch_selects_path_per_sample(assets, hier):
    full = make(small(), assets, hier).eval()
    kpo = make(keypoint_only(), assets, hier, seed=1).eval()
    load_keypoint_state_dict(kpo, keypoint_state_dict(full))
    kp = rand_kp(4, seed=3)
    images = torch.randn(4, 3, IMG, IMG)
    has = torch.tensor([True, False, True, False])
    with torch.no_grad():
        mixed = full(images, keypoints=kp, has_image=has)
        img_only = full(images[has], keypoints=kp[has])          # all-image batch
        no_img = kpo(keypoints=kp[~has])                          # keypoint-only model
        subset = full(images[has], keypoints=kp, has_image=has)   # images given for their rows only
        images2 = images.clone()
        images2[~has] = 100.0                                     # content of image-less rows is ignored
        mixed2 = full(images2, keypoints=kp, has_image=has)
    tol = dict(atol=1e-5, rtol=1e-4)
    # rows with images: cross-modal attention path, same as a pure image batch
    assert torch.allclose(mixed.kp.joints[has], img_only.kp.joints, **tol)
    assert torch.allclose(mixed.img.joints[has], img_only.img.joints, **tol)
    assert torch.allclose(mixed.vertices[has], img_only.vertices, **tol)
    # rows without: the MLP path, identical to the keypoint-only model; fused = keypoint branch
    assert torch.allclose(mixed.kp.joints[~has], no_img.kp.joints, **tol)
    assert torch.allclose(mixed.joints[~has], mixed.kp.joints[~has])
    assert torch.allclose(mixed.vertices[~has], no_img.vertices, **tol)
    assert torch.equal(mixed.joints, subset.joints) and torch.equal(mixed.joints, mixed2.joints)
    # fusion lambda = 0.5 on rows with images
    assert torch.allclose(mixed.joints[has], 0.5 * (mixed.kp.joints[has] + mixed.img.joints[has]), **tol)
    assert torch.allclose(mixed.camera[has], 0.5 * (mixed.kp.camera[has] + mixed.img.camera[has]), **tol)
    assert torch.allclose(mixed.vertices[has], 0.5 * (mixed.kp.full_vertices[has] + mixed.img.full_vertices[has]),
                          **tol)
    assert torch.equal(mixed.camera[~has], mixed.kp.camera[~has])
    # the image path really differs from the MLP path
    with torch.no_grad():
        alt = full(keypoints=kp[has], has_image=torch.zeros(2, dtype=torch.bool))
    assert not torch.allclose(alt.kp.joints, img_only.kp.joints, atol=1e-4)


def test_switch_mlp_not_used_when_images_present(assets, hier):
    m = make(small(), assets, hier).eval()
    kp, images = rand_kp(2), torch.randn(2, 3, IMG, IMG)
    with torch.no_grad():
        a = m(images, keypoints=kp).joints
        for layer in m.blocks[0].cross:
            for p in layer.kp_switch.parameters():
                p.add_(1.0)
        b = m(images, keypoints=kp).joints
        c = m(keypoints=kp).joints  # image-less rows do use it
    assert torch.equal(a, b)
    assert not torch.allclose(a, c)


def test_decoded_keypoints_feed_the_keypoint_branch(assets, hier):
    m = make(small(), assets, hier).eval()
    images = torch.randn(3, 3, IMG, IMG)
    kp = rand_kp(3)
    with torch.no_grad():
        auto = m(images)  # no keypoints: decoded from the heatmaps
        dec, conf = decode_heatmaps(auto.heatmaps, auto.offsets)
        assert torch.allclose(auto.keypoints, dec) and torch.allclose(auto.keypoint_confidence, conf)
        sel = torch.tensor([True, False, True])
        mixed = m(images, keypoints=kp, use_decoded_keypoints=sel)
    assert torch.allclose(mixed.keypoints[sel], dec[sel]) and torch.equal(mixed.keypoints[~sel], kp[~sel])
    with pytest.raises(ValueError):
        m(images[:1], keypoints=None, has_image=torch.tensor([True, False]))


# --- keypoint-only <-> full ----------------------------------------------------------------------
def test_keypoint_only_state_dict_round_trip(assets, hier):
    full = make(small(), assets, hier)
    kpo = make(keypoint_only(), assets, hier, seed=1)
    full_keys, kp_keys = set(full.state_dict()), set(kpo.state_dict())
    assert kp_keys < full_keys
    assert kp_keys == set(keypoint_state_dict(full))           # exactly the non-image keys
    kpo.load_state_dict(keypoint_state_dict(full), strict=True)  # full -> keypoint-only
    for k, v in kpo.state_dict().items():
        assert torch.equal(v, full.state_dict()[k])
    # keypoint-only (e.g. trained on MoCap) -> full: image side untouched
    other = make(keypoint_only(), assets, hier, seed=2)
    before = {k: v.clone() for k, v in full.state_dict().items() if is_image_key(k)}
    loaded = load_keypoint_state_dict(full, other.state_dict())
    assert set(loaded) == kp_keys
    sd = full.state_dict()
    assert all(torch.equal(sd[k], other.state_dict()[k]) for k in kp_keys)
    assert all(torch.equal(sd[k], v) for k, v in before.items())
    with pytest.raises(KeyError):
        load_keypoint_state_dict(full, {k: v for k, v in other.state_dict().items() if "kp_head" not in k})
    with pytest.raises(ValueError):  # other widths
        load_keypoint_state_dict(full, make(keypoint_only(small(gcn_hidden=64)), assets, hier).state_dict())


# --- backbone ------------------------------------------------------------------------------------
# a few keys/shapes of torchvision's mobilenet_v3_small().state_dict()
TV_SMALL = {
    "features.0.0.weight": (16, 3, 3, 3),
    "features.1.block.0.0.weight": (16, 1, 3, 3),
    "features.1.block.1.fc1.weight": (8, 16, 1, 1),
    "features.1.block.2.0.weight": (16, 16, 1, 1),
    "features.4.block.2.fc1.weight": (24, 96, 1, 1),
    "features.8.block.2.fc1.weight": (40, 144, 1, 1),
    "features.10.block.1.0.weight": (576, 1, 5, 5),
    "features.12.0.weight": (576, 96, 1, 1),
    "features.12.1.running_var": (576,),
}


def test_mobilenetv3_matches_torchvision_layout():
    s, lg = MobileNetV3("small"), MobileNetV3("large")
    # torchvision: 2,542,856 / 5,483,032 parameters including the classifier
    assert sum(p.numel() for p in s.parameters()) == 2542856 - (576 * 1024 + 1024 + 1024 * 1000 + 1000)
    assert sum(p.numel() for p in lg.parameters()) == 5483032 - (960 * 1280 + 1280 + 1280 * 1000 + 1000)
    sd = s.state_dict()
    for k, shape in TV_SMALL.items():
        assert tuple(sd[k].shape) == shape, k
    assert s.out_channels == (16, 24, 48, 576) and lg.out_channels == (24, 40, 112, 960)
    feats = s(torch.randn(1, 3, 224, 224))
    assert [f.shape[-1] for f in feats] == [56, 28, 14, 7]


def test_torchvision_state_dict_loader():
    src, dst = MobileNetV3("small"), MobileNetV3("small")
    sd = {f"module.{k}": v for k, v in src.state_dict().items()}
    sd["module.classifier.0.weight"] = torch.zeros(1024, 576)
    sd["module.classifier.3.bias"] = torch.zeros(1000)
    res = load_torchvision_state_dict(dst, sd)
    assert sorted(res["dropped"]) == ["classifier.0.weight", "classifier.3.bias"]
    assert all(torch.equal(v, dst.state_dict()[k]) for k, v in src.state_dict().items())
    with pytest.raises(RuntimeError):
        load_torchvision_state_dict(MobileNetV3("large"), sd)


def test_optional_backbones_when_installed():
    pytest.importorskip("timm")
    from train.model.backbones import build_backbone

    b = build_backbone("timm:resnet18")
    feats = b(torch.randn(1, 3, 64, 64))
    assert len(feats) == 4 and tuple(f.shape[1] for f in feats) == b.out_channels


# --- heatmaps, GCN, up-sampling ------------------------------------------------------------------
def test_heatmap_encode_decode_round_trip():
    kp = torch.rand(2, 17, 2) * 1.8 - 0.9
    heat, off, near = encode_heatmaps(kp, (56, 56))
    assert heat.shape == (2, 17, 56, 56) and off.shape == (2, 17, 2, 56, 56)
    assert off.abs().max() < 2.0 and torch.all(near.sum((2, 3)) > 0)
    dec, conf = decode_heatmaps(heat, off)
    assert torch.allclose(dec, kp, atol=1e-5)
    assert torch.all(conf > 0.8)
    # invisible keypoints: empty maps
    heat, off, near = encode_heatmaps(kp, (56, 56), visibility=torch.zeros(2, 17))
    assert heat.abs().max() == 0 and off.abs().max() == 0 and near.max() == 0


def test_semgcn_uses_skeleton_neighbours_only():
    edges = torch.tensor([[0, 1], [1, 2]])
    conv = SemGraphConv(2, 4, adjacency_from_edges(4, edges))
    x = torch.randn(4, 1, 2)  # node-major (K, B, C)
    y = conv(x).transpose(0, 1)
    x2 = x.clone()
    x2[3, 0] += 5.0  # node 3 has no neighbours
    y2 = conv(x2).transpose(0, 1)
    assert torch.allclose(y[0, :3], y2[0, :3]) and not torch.allclose(y[0, 3], y2[0, 3])


def _dense_upsampling(up_index, up_weight, coarse):
    """x_l = U_l (x_{l+1} - r) + r with dense U_l (float64): the up-sampling written out."""
    x = coarse.double()
    root = x.mean(dim=1, keepdim=True)
    levels = [x]
    for idx, w in zip(reversed(up_index), reversed(up_weight)):
        idx, w = torch.as_tensor(idx), torch.as_tensor(w, dtype=torch.float64)
        u = torch.zeros(idx.shape[0], levels[-1].shape[1], dtype=torch.float64)
        u.index_put_((torch.arange(idx.shape[0])[:, None].expand_as(idx), idx), w, accumulate=True)
        levels.append(torch.einsum("nm,bmc->bnc", u, levels[-1] - root) + root)
    return levels[::-1]


@pytest.mark.parametrize("affine", [True, False])
@pytest.mark.parametrize("batch", [1, 2, 9])  # CSR below MeshUpsampler.BAG_MIN_COLUMNS, embedding_bag above
def test_upsampler_paths_match_the_dense_formula_and_are_equivariant(hier, affine, batch):
    up_weight = [torch.as_tensor(w) for w in hier.up_weight]
    if not affine:  # rows no longer sum to one: translation must still pass through exactly
        gen = torch.Generator().manual_seed(1)
        up_weight = [w * (1.0 + 0.2 * torch.rand(w.shape, generator=gen)) for w in up_weight]
    up = MeshUpsampler([torch.as_tensor(i) for i in hier.up_index], up_weight)
    assert up._path(torch.zeros(batch, 1, 3)) == ("csr" if 3 * batch < up.BAG_MIN_COLUMNS else "bag")
    x = torch.randn(batch, hier.sizes[-1], 3, requires_grad=True)
    ref = _dense_upsampling(hier.up_index, up_weight, x.detach())
    a = up(x)
    up.learnable = True  # forces the gather path
    b = up(x)
    up.learnable = False
    for u, v, r in zip(a, b, ref):
        assert torch.allclose(u.double(), r, atol=2e-6) and torch.allclose(v.double(), r, atol=2e-6)
    assert [t.shape[1] for t in a] == list(hier.sizes)
    t = torch.tensor([1.0, -2.0, 3.0])
    assert torch.allclose(up(x + t)[0], a[0] + t, atol=1e-5)
    # learnable weights moved off one per row: translation still passes through exactly
    learn = MeshUpsampler([torch.as_tensor(i) for i in hier.up_index], up_weight, learnable=True)
    with torch.no_grad():
        for lvl in range(learn.num_steps):
            getattr(learn, f"weight_{lvl}").mul_(1.3)
    torch.testing.assert_close(learn(x.detach() + t)[0], learn(x.detach())[0] + t, atol=1e-5, rtol=0)
    # gradients of the fast path equal the gather path's
    g_fast, = torch.autograd.grad(a[0].square().sum() + a[1].sum(), x)
    g_gather, = torch.autograd.grad(b[0].square().sum() + b[1].sum(), x)
    assert torch.allclose(g_fast, g_gather, rtol=1e-4, atol=1e-4)


# --- tracing -------------------------------------------------------------------------------------
@pytest.mark.filterwarnings("ignore::torch.jit.TracerWarning")
def test_traced_inference_matches_eager(assets, hier):
    m = make(small(), assets, hier).eval()
    x = torch.randn(1, 3, IMG, IMG)
    wrapper = XFormerInference(m)
    with torch.no_grad():
        ref = wrapper(x)
        traced = torch.jit.trace(wrapper, (x,), check_trace=False)
        got = traced(x)
    for r, g in zip(ref, got):
        assert torch.allclose(r, g, atol=1e-5)
    k = make(keypoint_only(), assets, hier).eval()
    ki = KeypointInference(k)
    kp, c = rand_kp(1), torch.ones(1, 17)
    with torch.no_grad():
        ref = ki(kp, c)
        got = torch.jit.trace(ki, (kp, c), check_trace=False)(kp, c)
    for r, g in zip(ref, got):
        assert torch.allclose(r, g, atol=1e-5)


# --- open body model -----------------------------------------------------------------------------
def test_open_body_model_forward(tmp_path):
    if not (DATA / "open_body_neutral.npz").exists():
        pytest.skip("open body model not built")
    from smpl_layer import BodyModel
    from train.model import build_model

    body = BodyModel.load("open")
    assets = BodyAssets.from_body_model(body)
    assert assets.num_keypoints == 17 and assets.keypoint_regressor.shape == (17, body.num_vertices)
    assert assets.template_joints[0].abs().max() < 1e-5                       # centred on the pelvis
    head_top = int(body.v_template[:, 1].argmax())
    assert assets.template_vertices[head_top, 1] < -0.4  # camera frame: y points down, the head is up
    m = build_model("small", assets).eval()
    with torch.no_grad():
        out = m(torch.randn(1, 3, IMG, IMG))
    assert out.vertices.shape == (1, body.num_vertices, 3)
    assert m.num_coarse == 431  # the paper's coarse vertex count, on any mesh larger than it


# --- overfitting -----------------------------------------------------------------------------------
def test_overfits_a_tiny_mixed_batch(assets, hier):
    m = make(small(), assets, hier).train()
    loss = XFormerLoss.from_assets(assets, hier)
    kp, t = consistent_targets(assets, hier, 4, seed=0)
    images = torch.randn(4, 3, 32, 32, generator=torch.Generator().manual_seed(1))
    has = torch.tensor([True, False, True, False])
    steps = 200
    opt = torch.optim.Adam(m.parameters(), 1e-3, foreach=True)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    first = last = None
    for i in range(steps):
        total, _ = loss(m(images, keypoints=kp, has_image=has), t)
        opt.zero_grad()
        total.backward()
        opt.step()
        sched.step()
        first = float(total) if first is None else first
        last = float(total)
    assert last < first / 10, (first, last)


@pytest.mark.filterwarnings("ignore")
def test_onnx_export_matches_pytorch(assets, hier, tmp_path):
    pytest.importorskip("onnx")
    ort = pytest.importorskip("onnxruntime")
    m = make(small(), assets, hier).eval()
    wrapper = XFormerInference(m)
    path = str(tmp_path / "small.onnx")
    with torch.no_grad():
        torch.onnx.export(wrapper, (torch.randn(1, 3, IMG, IMG),), path, input_names=["images"],
                          output_names=["joints", "vertices", "camera", "keypoints"],
                          dynamic_axes={"images": {0: "batch"}}, opset_version=17, dynamo=False)
        x = torch.randn(3, 3, IMG, IMG)  # another batch size than the export's
        ref = wrapper(x)
    got = ort.InferenceSession(path, providers=["CPUExecutionProvider"]).run(None, {"images": x.numpy()})
    for r, g in zip(ref, got):
        assert r.shape == g.shape and float((r - torch.as_tensor(g)).abs().max()) < 1e-4
    # the keypoint branch as the ready configs build it (normalised input, concatenated pooling)
    k = make(keypoint_only(normalize_input=True, global_pool="concat", keypoint_tokens=False), assets, hier).eval()
    ki, path = KeypointInference(k), str(tmp_path / "keypoint.onnx")
    with torch.no_grad():
        torch.onnx.export(ki, (rand_kp(1), torch.ones(1, 17)), path, input_names=["keypoints", "confidence"],
                          output_names=["joints", "vertices", "camera"],
                          dynamic_axes={"keypoints": {0: "batch"}, "confidence": {0: "batch"}}, opset_version=17,
                          dynamo=False)
        kp, conf = rand_kp(3, seed=4), torch.rand(3, 17)
        ref = ki(kp, conf)
    got = ort.InferenceSession(path, providers=["CPUExecutionProvider"]).run(
        None, {"keypoints": kp.numpy(), "confidence": conf.numpy()})
    for r, g in zip(ref, got):
        assert r.shape == g.shape and float((r - torch.as_tensor(g)).abs().max()) < 1e-4
