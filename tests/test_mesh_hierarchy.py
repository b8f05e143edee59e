"""Mesh hierarchy (train/model/mesh_hierarchy.py, cached by train/tasks/hierarchy_cache.py): sizes, selection,
up-sampling, cache."""
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from train.model import synthetic_body_assets
from train.tasks.hierarchy_cache import (
    HierarchyConfig,
    build_mesh_hierarchy,
    default_cache_dir,
    load_hierarchy,
)

DATA = Path(__file__).resolve().parents[1] / "smpl_layer" / "data"


@pytest.fixture(scope="module")
def sphere():
    m = trimesh.creation.icosphere(subdivisions=4)  # 2562 vertices, unit radius
    return m.vertices.astype(np.float32), m.faces.astype(np.int64)


@pytest.fixture(scope="module")
def hier(sphere):
    return build_mesh_hierarchy(*sphere, cache=False)


def test_sizes_follow_ceil_quarter(hier, sphere):
    assert hier.sizes == (2562, 641, 161)
    body = synthetic_body_assets(6890)
    h = build_mesh_hierarchy(body.template_vertices, body.faces, cache=False)
    assert h.sizes == (6890, 1723, 431)  # METRO's SMPL hierarchy sizes


def test_selection_nested_and_unique(hier):
    full = hier.select_full
    assert np.array_equal(full[0], np.arange(hier.sizes[0]))
    for lvl in (1, 2):
        assert len(np.unique(full[lvl])) == hier.sizes[lvl]
        assert set(full[lvl]) <= set(full[lvl - 1])  # coarser levels select from finer ones


def test_upsampling_rows_are_convex_and_local(hier, sphere):
    v = sphere[0]
    for lvl in range(2):
        w = hier.up_weight[lvl]
        assert np.allclose(w.sum(1), 1.0, atol=1e-5)   # affine: translation equivariant
        assert w.min() >= 0.0                           # convex: no extrapolation
        # every vertex combines coarse vertices near it (a few spacings at most)
        src, tgt = hier.downsample(v, lvl + 1), hier.downsample(v, lvl)
        d = np.linalg.norm(src[hier.up_index[lvl]] - tgt[:, None], axis=-1)
        assert (d * (w > 0)).max() < 0.5
    # kept vertices are reproduced exactly
    kept = hier.select[0]
    assert np.allclose(hier.up_weight[0][kept, 0], 1.0) and np.array_equal(hier.up_index[0][kept, 0],
                                                                              np.arange(len(kept)))


def test_round_trip_error_small_on_template(hier, sphere):
    v = sphere[0]
    for lvl, tol_mean, tol_max in ((1, 0.004, 0.02), (2, 0.015, 0.05)):  # unit sphere
        back = hier.upsample(hier.downsample(v, lvl), lvl)
        err = np.linalg.norm(back - v, axis=1)
        assert err.mean() < tol_mean and err.max() < tol_max, (lvl, err.mean(), err.max())


def test_round_trip_translation_equivariant(hier, sphere):
    v = sphere[0].astype(np.float64)
    t = np.array([0.3, -2.0, 5.0])
    a = hier.upsample(hier.downsample(v, 2) + t, 2)
    b = hier.upsample(hier.downsample(v, 2), 2) + t
    assert np.abs(a - b).max() < 1e-5
    # torch path agrees with numpy
    vt = torch.as_tensor(v, dtype=torch.float32)[None]
    bt = hier.upsample(hier.downsample(vt, 2), 2)
    assert np.abs(bt[0].numpy() - (b - t)).max() < 1e-5


def test_sparse_matrix_matches_index_form(hier, sphere):
    v = sphere[0]
    c = hier.downsample(v, 1)
    dense = hier.upsampling_matrix(0) @ c
    assert np.allclose(dense, hier.upsample(c, 1), atol=1e-6)


def test_cache_roundtrip_and_key(tmp_path, sphere, monkeypatch):
    v, f = sphere
    h1 = build_mesh_hierarchy(v, f, cache_dir=tmp_path)
    files = list((tmp_path / "mesh_hierarchy").glob("*.npz"))
    assert len(files) == 1 and files[0].stem == h1.key
    h2 = build_mesh_hierarchy(v, f, cache_dir=tmp_path)  # read back
    for a, b in zip(h1.up_weight + h1.up_index + h1.select, h2.up_weight + h2.up_index + h2.select):
        assert np.array_equal(a, b)
    # different faces (same vertices) -> another key
    f2 = f[:, [0, 2, 1]]
    assert build_mesh_hierarchy(v, f2, cache=False).key != h1.key
    # other parameters -> another key
    assert build_mesh_hierarchy(v, f, HierarchyConfig(factors=(4, 8)), cache=False).key != h1.key
    # the default cache dir honours the overrides
    monkeypatch.setenv("XFORMER_CACHE_DIR", str(tmp_path / "x"))
    assert default_cache_dir() == tmp_path / "x"
    monkeypatch.delenv("XFORMER_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert default_cache_dir() == tmp_path / "xdg" / "xformer-mocap"
    # a corrupt cache entry is rebuilt
    files[0].write_bytes(b"not an npz")
    h3 = build_mesh_hierarchy(v, f, cache_dir=tmp_path)
    assert h3.sizes == h1.sizes and load_hierarchy(files[0]).key == h1.key


def test_disconnected_parts_get_upsampled(tmp_path):
    a = trimesh.creation.icosphere(subdivisions=2)
    b = trimesh.creation.icosphere(subdivisions=1)
    b.vertices = b.vertices * 0.1 + [3.0, 0, 0]  # small far island: maybe no kept vertex of its own
    v = np.concatenate([a.vertices, b.vertices]).astype(np.float32)
    f = np.concatenate([a.faces, b.faces + len(a.vertices)])
    h = build_mesh_hierarchy(v, f, cache=False)
    assert np.isfinite(h.up_weight[0]).all() and np.allclose(h.up_weight[0].sum(1), 1, atol=1e-5)
    back = h.upsample(h.downsample(v, 2), 2)
    assert np.isfinite(back).all()


def test_open_body_model_hierarchy():
    if not (DATA / "open_body_neutral.npz").exists():
        pytest.skip("open body model not built")
    from smpl_layer import BodyModel
    from train.model import BodyAssets

    assets = BodyAssets.from_body_model(BodyModel.load("open"))
    h = build_mesh_hierarchy(assets.template_vertices, assets.faces, cache=False)
    v = assets.num_vertices
    assert h.sizes == (v, -(-v // 4), -(-(-(-v // 4)) // 4))
    t = assets.template_vertices.numpy()
    err = np.linalg.norm(h.upsample(h.downsample(t, 2), 2) - t, axis=1)
    assert err.mean() < 0.006 and np.percentile(err, 99) < 0.03  # metres: 3 mm mean, 19 mm p99 measured


@pytest.fixture(scope="module")
def posed_open_bodies():
    """The open body, 96 posed training bodies (what tasks fit the up-sampling on) and 50 posed
    bodies from held-out clips of the shipped CMU set (what it is tested on)."""
    from smpl_layer import BodyModel
    from synth.motion.motion_file import SHIPPED, read_motion_set
    from train.tasks.task_assets import hierarchy_bodies, split_frames

    body = BodyModel.load("open")
    ms = read_motion_set(SHIPPED["cmu"])
    rows = np.random.default_rng(0).choice(split_frames(ms, "val"), 50, replace=False)
    return body, hierarchy_bodies(body), body(ms.pose[rows].astype(np.float32)).vertices.astype(np.float64)


@pytest.mark.parametrize("counts,level,max_mm,mean_mm", [((1723, 431), 2, 30.0, 1.0), ((216, 54), 1, 200.0, 6.0),
                                                          ((216, 54), 2, 150.0, 10.0)])
def test_upsampling_follows_posed_bodies(posed_open_bodies, counts, level, max_mm, mean_mm):
    """Exact coarse meshes of posed bodies (selection) up-sampled back: within the body's parts the
    fine vertices follow their own part (template-fitted: 7.9 / 11.0 / 35.2 mm mean, 228-602 mm max)."""
    from train.model.mesh_hierarchy import body_hierarchy_config

    body, train_bodies, bodies = posed_open_bodies
    h = build_mesh_hierarchy(body.v_template, body.faces, body_hierarchy_config(counts), cache=False,
                             skin_weights=body.weights, posed=train_bodies)
    err = np.linalg.norm(h.upsample(h.downsample(bodies, level), level) - bodies, axis=-1) * 1000
    assert err.max() < max_mm and err.mean() < mean_mm, (err.mean(), err.max())
    for w in h.up_weight:  # affine rows (translation equivariant), bounded below (before rows are normalised)
        assert np.allclose(w.sum(1), 1, atol=1e-4) and w.min() >= -0.3 * 1.05
    # kept vertices map onto themselves at every level
    np.testing.assert_allclose(h.upsample(h.downsample(bodies, level), level)[:, h.select_full[level]],
                               bodies[:, h.select_full[level]], atol=1e-5)


def test_key_changes_with_the_skinned_build(posed_open_bodies):
    from train.model.mesh_hierarchy import body_hierarchy_config, hierarchy_key

    body, train_bodies, _ = posed_open_bodies
    cfg = body_hierarchy_config((216, 54))
    plain = hierarchy_key(body.v_template, body.faces, cfg)
    skinned = hierarchy_key(body.v_template, body.faces, cfg, body.weights)
    posed = hierarchy_key(body.v_template, body.faces, cfg, body.weights, train_bodies)
    other = hierarchy_key(body.v_template, body.faces, HierarchyConfig(counts=(216, 54), num_neighbors=8,
                                                                       num_candidates=16, min_weight=-0.2),
                          body.weights, train_bodies)
    assert len({plain, skinned, posed, other}) == 4
    # geometry-only hierarchies keep the keys they had before the skinned parameters existed
    assert hierarchy_key(body.v_template, body.faces, HierarchyConfig(counts=(216, 54))) == \
        "abaa906210b263ec2a6859e1623cc0e2"  # the key before (same code path, checked against it)
