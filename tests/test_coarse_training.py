"""Training without the full mesh: composed coarse regressors, level-1 vertex targets, vertex-count
hierarchies, input normalisation and the time-horizon schedule give what the full computation gives."""
import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from train_stubs import model_spec_for

from train.engine.optim import lr_factor
from train.model import XFormer, get_config, synthetic_body_assets
from train.model.losses import LossWeights, Targets, XFormerLoss
from train.tasks.hierarchy_cache import HierarchyConfig, build_mesh_hierarchy
from train.tasks.spec import build_task

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    assets = synthetic_body_assets(num_vertices=600, seed=3)
    hier = build_mesh_hierarchy(assets.template_vertices, assets.faces, HierarchyConfig(counts=(150, 40)),
                                cache_dir=tmp_path_factory.mktemp("hier"))
    cfg = get_config("keypoint-only", d_model=32, num_heads=4, gcn_hidden=16, gcn_blocks=1,
                     mesh_sizes=(150, 40), normalize_input=True)
    torch.manual_seed(0)
    model = XFormer(cfg, assets, hier).eval()
    return assets, hier, model


def test_vertex_count_hierarchy_is_nested_with_the_asked_sizes(setup):
    _, hier, model = setup
    assert hier.sizes == (600, 150, 40) and model.num_coarse == 40
    sel1, sel2 = hier.select_full[1], hier.select_full[2]
    assert set(sel2.tolist()) <= set(sel1.tolist())
    with pytest.raises(ValueError):
        HierarchyConfig(counts=(40, 150))
    assert HierarchyConfig().level_sizes(6890) == (1723, 431)  # the ratio rule is unchanged


def test_dense_up_sampling_equals_the_network_up_sampler(setup):
    _, hier, model = setup
    coarse = torch.randn(3, 40, 3, dtype=torch.float64)
    full = model.upsampler(coarse)[0]
    A = torch.as_tensor(hier.dense_from_coarsest())
    torch.testing.assert_close(A @ coarse, full, atol=1e-9, rtol=0)
    levels = model.upsampler(coarse.float(), finest=1)
    assert levels[0] is None and levels[1].shape == (3, 150, 3)


def test_loss_without_the_full_mesh_equals_the_loss_with_it(setup):
    assets, hier, model = setup
    g = torch.Generator().manual_seed(1)
    b = 4
    kp = torch.rand(b, assets.num_keypoints, 2, generator=g) * 1.6 - 0.8
    conf = torch.ones(b, assets.num_keypoints)
    full = model(keypoints=kp, keypoint_confidence=conf)
    part = model(keypoints=kp, keypoint_confidence=conf, full_mesh=False)
    assert part.kp.vertices[0] is None and part.vertices is None
    torch.testing.assert_close(part.kp.vertices[1], full.kp.vertices[1])
    verts = torch.randn(b, assets.num_vertices, 3, generator=g) * 0.3
    t_full = Targets(keypoints2d=torch.rand(b, assets.num_keypoints, 2, generator=g), joints3d=torch.randn(b, 24, 3),
                     vertices=verts, has_vertices=torch.ones(b))
    sel1 = torch.as_tensor(hier.select_full[1])
    t_part = Targets(keypoints2d=t_full.keypoints2d, joints3d=t_full.joints3d, vertices=verts[:, sel1],
                     has_vertices=torch.ones(b))
    loss = XFormerLoss.from_assets(assets, hier, LossWeights(vertex_levels=(0.0, 1.0, 1.0)))
    assert not loss.needs_full_mesh and torch.equal(loss.vertex_targets(), sel1)
    _, a = loss(full, t_full)
    _, c = loss(part, t_part)
    for key in ("kp/joints", "kp/joints_reg", "kp/proj", "kp/vertices"):
        torch.testing.assert_close(c[key], a[key], atol=1e-5, rtol=1e-5, msg=key)
    with pytest.raises(ValueError, match="weights a finer level"):
        XFormerLoss.from_assets(assets, hier)(part, t_part)


def test_camera_of_normalised_input_projects_like_the_raw_input(setup):
    """A normalised-input model predicts the same 2D wherever the person sits and however large it is."""
    assets, _, model = setup
    g = torch.Generator().manual_seed(2)
    kp = torch.rand(2, assets.num_keypoints, 2, generator=g) * 0.8 - 0.4
    conf = torch.ones(2, assets.num_keypoints)
    a = model(keypoints=kp, keypoint_confidence=conf)
    moved = model(keypoints=kp * 1.3 + torch.tensor([0.2, -0.1]), keypoint_confidence=conf)
    torch.testing.assert_close(moved.kp.joints, a.kp.joints, atol=1e-5, rtol=0)  # the 3D does not change
    proj_a = a.camera[:, None, :1] * (a.joints[..., :2] + a.camera[:, None, 1:])
    proj_m = moved.camera[:, None, :1] * (moved.joints[..., :2] + moved.camera[:, None, 1:])
    torch.testing.assert_close(proj_m, proj_a * 1.3 + torch.tensor([0.2, -0.1]), atol=1e-5, rtol=0)


def test_time_horizon_schedule_follows_the_clock():
    sched = SimpleNamespace(name="cosine", warmup_steps=10, min_lr_ratio=0.05, step_every=0, gamma=0.1)
    assert lr_factor(5, sched, 1000, progress=0.9) == pytest.approx(0.6)  # warm-up first
    assert lr_factor(500, sched, 1000, progress=0.0) == pytest.approx(1.0)
    assert lr_factor(20, sched, 1000, progress=0.5) == pytest.approx(0.05 + 0.95 * 0.5)
    assert lr_factor(20, sched, 1000, progress=2.0) == pytest.approx(0.05)
    mid = lr_factor(505, sched, 1000)
    assert mid == pytest.approx(0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * 0.5)))


def test_task_reads_only_the_vertices_its_loss_needs():
    spec = model_spec_for({"name": "keypoint-only", "xformer": {"mesh_sizes": [431, 108]}},
                          {"vertex_levels": [0, 1, 1]})
    task = build_task(spec)
    assert task.vertex_index.shape == (431,) and task.model.num_coarse == 108
    full = build_task(dict(spec, loss_weights={}))
    np.testing.assert_array_equal(full.vertex_index, np.arange(full.num_vertices))
