"""Losses (train/model/losses.py) and metrics (train/evaluation/metrics.py)."""
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from train.evaluation.metrics import mpjpe, pa_mpjpe, procrustes_align, pve, root_center
from train.model import synthetic_body_assets
from train.model.heads import project_weak_perspective
from train.model.heatmaps import encode_heatmaps
from train.model.losses import LossWeights, Targets, XFormerLoss, masked_l1
from train.model.xformer import BranchOutput, XFormerOutput
from train.tasks.hierarchy_cache import build_mesh_hierarchy

torch.set_num_threads(1)


# --- numpy reference (per sample, SPIN-style similarity transform) -------------------------------
def np_procrustes(s1, s2, reflection_fix=True):
    """Align s1 (N,3) onto s2 (N,3) with scale, rotation and translation."""
    x1, x2 = s1.T, s2.T
    mu1, mu2 = x1.mean(1, keepdims=True), x2.mean(1, keepdims=True)
    x1, x2 = x1 - mu1, x2 - mu2
    var1 = np.sum(x1 ** 2)
    k = x1 @ x2.T
    u, _, vh = np.linalg.svd(k)
    v = vh.T
    z = np.eye(3)
    if reflection_fix:
        z[-1, -1] *= np.sign(np.linalg.det(u @ v.T))
    r = v @ z @ u.T
    scale = np.trace(r @ k) / var1
    t = mu2 - scale * (r @ mu1)
    return (scale * r @ s1.T + t).T


def np_pa_mpjpe(p, g):
    return np.mean([np.linalg.norm(np_procrustes(a, b) - b, axis=1).mean() for a, b in zip(p, g)]) * 1000


def random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return q


# --- metrics -------------------------------------------------------------------------------------------
def test_procrustes_recovers_similarity_transform_exactly():
    rng = np.random.default_rng(0)
    gt = rng.normal(size=(8, 17, 3))
    pred = np.empty_like(gt)
    for i in range(8):  # pred = s R gt + t, undone exactly by the alignment
        pred[i] = rng.uniform(0.3, 3.0) * gt[i] @ random_rotation(rng).T + rng.normal(size=3) * 5
    aligned = procrustes_align(torch.tensor(pred), torch.tensor(gt))
    assert torch.allclose(aligned, torch.tensor(gt), atol=1e-9)
    assert float(pa_mpjpe(torch.tensor(pred, dtype=torch.float32), torch.tensor(gt, dtype=torch.float32))) < 1e-3
    # float32 in, float32 out
    assert procrustes_align(torch.tensor(pred, dtype=torch.float32), torch.tensor(gt, dtype=torch.float32)).dtype \
        == torch.float32


def test_procrustes_does_not_reflect():
    rng = np.random.default_rng(1)
    gt = rng.normal(size=(4, 14, 3))
    mirrored = gt * np.array([-1.0, 1.0, 1.0])  # a reflection: no rotation reaches it
    e = pa_mpjpe(torch.tensor(mirrored), torch.tensor(gt), reduction="none").numpy()
    assert np.all(e > 1.0)  # mm
    ref = [np.linalg.norm(np_procrustes(a, b) - b, axis=1).mean() * 1000 for a, b in zip(mirrored, gt)]
    assert np.allclose(e, ref, atol=1e-6)
    no_fix = [np.linalg.norm(np_procrustes(a, b, reflection_fix=False) - b, axis=1).mean() for a, b in
              zip(mirrored, gt)]
    assert max(no_fix) < 1e-9  # what an implementation without the fix would report


def test_pa_mpjpe_matches_numpy_reference():
    rng = np.random.default_rng(2)
    gt = rng.normal(scale=0.3, size=(16, 14, 3))
    pred = gt + rng.normal(scale=0.05, size=gt.shape)
    pred = pred @ random_rotation(rng).T * 1.3 + 0.5
    ours = float(pa_mpjpe(torch.tensor(pred), torch.tensor(gt)))
    assert abs(ours - np_pa_mpjpe(pred, gt)) < 1e-6
    # a mask fits on the valid joints only, like the reference on the subset
    mask = torch.ones(16, 14)
    mask[:, 10:] = 0
    masked = float(pa_mpjpe(torch.tensor(pred), torch.tensor(gt), mask=mask))
    assert abs(masked - np_pa_mpjpe(pred[:, :10], gt[:, :10])) < 1e-6


def test_mpjpe_root_alignment_and_units():
    gt = torch.randn(3, 24, 3)
    assert float(mpjpe(gt + torch.tensor([1.0, 2.0, 3.0]), gt)) < 1e-3  # translation removed (mm)
    pred = gt.clone()
    pred[:, 5] += torch.tensor([0.024, 0.0, 0.0])  # one joint 24 mm off
    assert abs(float(mpjpe(pred, gt)) - 1.0) < 1e-3   # 24 mm / 24 joints
    assert mpjpe(pred, gt, reduction="none").shape == (3,)
    # mean of several joints as the root (mid-hip of a 14-joint set)
    hips = [2, 3]
    c = root_center(gt, hips)
    assert torch.allclose(c[:, hips].mean(1), torch.zeros(3, 3), atol=1e-6)
    assert float(mpjpe(gt + 5.0, gt, root=hips)) < 1e-3
    # without root alignment the offset counts
    assert abs(float(mpjpe(gt + torch.tensor([0.003, 0.004, 0.0]), gt, root=None)) - 5.0) < 1e-3


def test_pve_with_roots():
    gv = torch.randn(2, 50, 3)
    pv = gv + torch.tensor([0.1, 0, 0])
    assert abs(float(pve(pv, gv)) - 100.0) < 1e-3
    assert float(pve(pv, gv, pred_root=pv[:, 0], gt_root=gv[:, 0])) < 1e-3


# --- losses --------------------------------------------------------------------------------------------
def test_masked_l1_normalised_by_mask_sum():
    pred = torch.zeros(2, 4, 3, requires_grad=True)
    tgt = torch.ones(2, 4, 3)
    tgt[1] = float("nan")  # a sample without the label may hold anything
    mask = torch.tensor([[1, 1, 0, 0], [0, 0, 0, 0]], dtype=torch.float32)
    val = masked_l1(pred, tgt, mask)
    assert float(val.detach()) == pytest.approx(1.0)
    val.backward()
    assert torch.isfinite(pred.grad).all() and pred.grad[1].abs().sum() == 0
    empty = masked_l1(pred, tgt, torch.zeros(2, 4))
    assert float(empty.detach()) == 0.0 and empty.requires_grad


@pytest.fixture(scope="module")
def setup():
    assets = synthetic_body_assets(162, num_joints=6, num_keypoints=5)
    hier = build_mesh_hierarchy(assets.template_vertices, assets.faces, cache=False)
    return assets, hier


def fake_output(assets, hier, b, noise=0.0, has_image=None, seed=0):
    """An XFormerOutput whose branches predict template-ish bodies (+ noise)."""
    g = torch.Generator().manual_seed(seed)
    coarse = hier.downsample(assets.template_vertices, 2)[None].repeat(b, 1, 1)
    coarse = coarse + noise * torch.randn(coarse.shape, generator=g)
    levels = tuple(hier.upsample(coarse, 2, lvl) for lvl in range(3))
    joints = torch.einsum("jv,bvc->bjc", assets.joint_regressor, levels[0]) + noise * torch.randn(
        b, assets.num_joints, 3, generator=g)
    cam = torch.tensor([[0.9, 0.05, -0.02]]).repeat(b, 1)
    branch = BranchOutput(joints, levels, cam)
    has = torch.zeros(b, dtype=torch.bool) if has_image is None else has_image
    return XFormerOutput(joints, levels[0], cam, branch, None, has, torch.zeros(b, assets.num_keypoints, 2),
                         torch.ones(b, assets.num_keypoints))


def exact_targets(assets, out):
    v = out.kp.vertices[0].detach()
    kp3 = torch.einsum("kv,bvc->bkc", assets.keypoint_regressor, v)
    b = v.shape[0]
    return Targets(keypoints2d=project_weak_perspective(kp3, out.kp.camera.detach()),
                   keypoints2d_vis=torch.ones(b, assets.num_keypoints),
                   joints3d=torch.einsum("jv,bvc->bjc", assets.joint_regressor, v),
                   joints3d_vis=torch.ones(b, assets.num_joints), vertices=v, has_vertices=torch.ones(b))


def test_branch_terms_vanish_at_the_ground_truth(setup):
    assets, hier = setup
    loss = XFormerLoss.from_assets(assets, hier)
    out = fake_output(assets, hier, 3)
    t = exact_targets(assets, out)
    terms = loss.branch_terms(out.kp, t, torch.ones(3))
    for k, v in terms.items():
        assert float(v) < 1e-6, k


def test_terms_masked_per_sample_and_normalised(setup):
    assets, hier = setup
    loss = XFormerLoss.from_assets(assets, hier)
    out = fake_output(assets, hier, 4, noise=0.05)
    t = exact_targets(assets, fake_output(assets, hier, 4, seed=1))
    # sample 0 alone, vs a batch where samples 1-3 lack every 3D label (and hold garbage)
    one = loss.branch_terms(
        BranchOutput(out.kp.joints[:1], tuple(v[:1] for v in out.kp.vertices), out.kp.camera[:1]),
        Targets(joints3d=t.joints3d[:1], vertices=t.vertices[:1]), torch.ones(1))
    t_mixed = Targets(joints3d=torch.cat([t.joints3d[:1], torch.full_like(t.joints3d[1:], 1e6)]),
                      joints3d_vis=torch.tensor([[1.0] * assets.num_joints] + [[0.0] * assets.num_joints] * 3),
                      vertices=torch.cat([t.vertices[:1], torch.full_like(t.vertices[1:], float("nan"))]),
                      has_vertices=torch.tensor([1.0, 0, 0, 0]))
    mixed = loss.branch_terms(out.kp, t_mixed, torch.ones(4))
    for k in ("joints", "joints_reg", "vertices"):
        assert float(mixed[k]) == pytest.approx(float(one[k]), rel=1e-5), k
    # per-keypoint visibility masks L_proj the same way
    vis = torch.ones(4, assets.num_keypoints)
    vis[:, 0] = 0
    bad = t.keypoints2d.clone()
    bad[:, 0] = 50.0
    p1 = loss.branch_terms(out.kp, Targets(keypoints2d=bad, keypoints2d_vis=vis), torch.ones(4))["proj"]
    p2 = loss.branch_terms(out.kp, Targets(keypoints2d=t.keypoints2d, keypoints2d_vis=vis), torch.ones(4))["proj"]
    assert float(p1) == pytest.approx(float(p2))


def test_image_terms_only_on_image_rows(setup):
    assets, hier = setup
    b, k, h = 3, assets.num_keypoints, 16
    has = torch.tensor([True, False, True])
    loss = XFormerLoss.from_assets(assets, hier)
    out = fake_output(assets, hier, b, has_image=has)
    kp = torch.rand(b, k, 2) * 1.6 - 0.8
    gt_heat, gt_off, _ = encode_heatmaps(kp, (h, h))
    out.heatmaps, out.offsets = gt_heat.clone(), gt_off.clone()
    t = Targets(keypoints2d=kp, keypoints2d_vis=torch.ones(b, k))
    l_heat, l_off = loss.heatmap_terms(out, t)
    assert float(l_heat) < 1e-6 and float(l_off) < 1e-6
    out.heatmaps[1] += 1.0  # row without an image: ignored
    out.offsets[1] += 1.0
    l_heat, l_off = loss.heatmap_terms(out, t)
    assert float(l_heat) < 1e-6 and float(l_off) < 1e-6
    out.heatmaps[0, 0] += 0.01  # rows with an image: L1 norm of the map, mean over visible keypoints
    l_heat, _ = loss.heatmap_terms(out, t)
    assert float(l_heat) == pytest.approx(0.01 * h * h / (2 * k), rel=1e-4)
    # offsets away from the keypoint: ignored in "disk" mode, counted in "all" mode
    far = torch.zeros_like(out.offsets)
    far[0, 0, 0] = 1.0
    far = far * (gt_off.abs().sum(2, keepdim=True) == 0)
    out.offsets = gt_off + far
    assert float(loss.heatmap_terms(out, t)[1]) < 1e-6
    loss_all = XFormerLoss.from_assets(assets, hier, offset_region="all")
    assert float(loss_all.heatmap_terms(out, t)[1]) > 0.1
    # no image anywhere: no L_map
    out2 = fake_output(assets, hier, b)
    assert float(loss.heatmap_terms(out2, t)[0]) == 0.0


def test_consistency_gradients_reach_both_sides(setup):
    assets, hier = setup
    loss = XFormerLoss.from_assets(assets, hier)
    mha = torch.randn(2, 7, 8, requires_grad=True)
    mlp = torch.randn(2, 7, 8, requires_grad=True)
    out = SimpleNamespace(consistency=[(mha, mlp)], joints=torch.zeros(1, requires_grad=True))
    c = loss.consistency_term(out)
    assert float(c.detach()) == pytest.approx(float(((mha - mlp) ** 2).mean().detach()))
    c.backward()
    assert mha.grad.abs().sum() > 0 and mlp.grad.abs().sum() > 0
    assert torch.allclose(mha.grad, -mlp.grad)  # no stop-gradient on F_kp^MHA
    empty = loss.consistency_term(SimpleNamespace(consistency=[], joints=torch.zeros(1, requires_grad=True)))
    assert float(empty.detach()) == 0.0


def test_total_is_the_weighted_sum(setup):
    assets, hier = setup
    w = LossWeights(vertices=2.0, joints=3.0, joints_reg=5.0, proj=7.0, keypoint_branch=0.5)
    loss = XFormerLoss.from_assets(assets, hier, w)
    out = fake_output(assets, hier, 2, noise=0.03)
    t = exact_targets(assets, fake_output(assets, hier, 2, seed=4))
    total, terms = loss(out, t)
    expect = 0.5 * (2 * terms["kp/vertices"] + 3 * terms["kp/joints"] + 5 * terms["kp/joints_reg"]
                    + 7 * terms["kp/proj"]) + w.consistency * terms["cons"]
    assert float(total) == pytest.approx(float(expect), rel=1e-6)
    assert "img/joints" not in terms  # no image branch output
    with pytest.raises(ValueError):
        XFormerLoss.from_assets(assets, hier, LossWeights(vertex_levels=(1.0, 1.0)))
    with pytest.raises(ValueError):
        XFormerLoss.from_assets(assets, hier, offset_region="everywhere")


def test_pve_is_aligned_on_each_mesh_own_pelvis():
    """Joints that sit anywhere (the root-aligned joint loss leaves their translation free) do
    not enter PVE when the pelvis regressor is given: an exact mesh scores 0 mm."""
    from train.evaluation.evaluate import batch_metrics

    g = torch.Generator().manual_seed(0)
    gj, gv = torch.randn(3, 24, 3, generator=g), torch.randn(3, 50, 3, generator=g)
    w = torch.rand(50, generator=g)
    w = w / w.sum()
    batch = {"joints_3d": gj, "vertices": gv, "has_3d": torch.ones(3), "has_vertices": torch.ones(3)}
    off = torch.tensor([0.3, -0.2, 0.5])
    pred = {"joints": gj + off, "vertices": gv.clone()}
    m = batch_metrics(dict(pred, root_weights=w), batch)
    assert float(m["pve"].abs().max()) < 1e-3 and float(m["mpjpe"].abs().max()) < 1e-3
    shifted = batch_metrics(pred, batch)["pve"]  # aligned on the joints' root instead
    torch.testing.assert_close(shifted, torch.full((3,), float(off.norm()) * 1000), rtol=1e-4, atol=1e-3)


def test_surface_metrics_on_a_known_mesh():
    """A unit square of two triangles: one vertex moved across the diagonal flips one face of two
    and shortens two of five edges by log(1 / 0.8246) = 0.193; a mesh twice as large turns no face."""
    from train.evaluation.metrics import edge_log_ratio, edges_stretched, faces_turned, mesh_edges

    gt = torch.tensor([[[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]], dtype=torch.float64)
    faces = torch.tensor([[0, 1, 2], [0, 2, 3]])
    edges = mesh_edges(faces)
    assert edges.tolist() == [[0, 1], [0, 2], [0, 3], [1, 2], [2, 3]]
    pred = gt.clone()
    pred[0, 3] = torch.tensor([0.8, 0.2, 0.0], dtype=torch.float64)
    assert faces_turned(pred, gt, faces).item() == pytest.approx(50.0)
    assert faces_turned(gt, gt, faces).item() == 0.0
    r = edge_log_ratio(pred, gt, edges)[0]
    np.testing.assert_allclose(r.numpy(), [0, 0, -np.log(np.sqrt(0.68)), 0, -np.log(np.sqrt(0.68))], atol=1e-12)
    assert edges_stretched(pred, gt, edges, 0.1).item() == pytest.approx(40.0)
    assert edges_stretched(pred, gt, edges).item() == 0.0
    assert edges_stretched(2 * gt, gt, edges).item() == 100.0 and faces_turned(2 * gt, gt, faces).item() == 0.0
