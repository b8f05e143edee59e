"""The batched training path over MoCap shards (train.data.batched) against the per-sample one."""

import numpy as np
import pytest
import torch
from synth_helpers import cli

from smpl_layer.keypoints import COCO17_FLIP, SMPL24_FLIP
from train.config import AugmentConfig
from train.data.augment import FlipMaps, vertex_mirror_map
from train.data.batched import counter_uniform
from train.data.collate import collate
from train.data.mixing import MixedDataset, SampleBatch
from train.data.shard_source import MocapSource


@pytest.fixture(scope="module")
def shards(tmp_path_factory):
    out = tmp_path_factory.mktemp("batched") / "mocap"
    r = cli("generate", "--out", out, "--num-samples", 48, "--seed", 5, "--quiet", "samples_per_shard=20",
            "noise.dropout_prob=0.2", "noise.std_px=2", timeout=300)
    assert r.returncode == 0, r.stderr
    return out


@pytest.fixture(scope="module")
def mirror():
    from smpl_layer import BodyModel

    return vertex_mirror_map(BodyModel.load("open").v_template)


def _source(shards, mirror, vertex_index, **aug):
    src = MocapSource(shards, augment=AugmentConfig(**aug) if aug else None,
                      flip_maps=FlipMaps(COCO17_FLIP, SMPL24_FLIP, mirror))
    src.vertex_index = vertex_index
    return src


@pytest.mark.parametrize("flip", [0.0, 1.0])
def test_batch_equals_per_sample_path(shards, mirror, flip):
    """With deterministic augmentation (flip always or never, fixed scale) both paths give the same arrays."""
    vidx = np.arange(0, 13348, 7)
    aug = dict(flip_prob=flip, scale_min=1.05, scale_max=1.05)
    src = _source(shards, mirror, vidx, **aug)
    index = np.array([0, 19, 20, 33, 47, 5])
    b = src.get_batch(index, np.arange(len(index)) + 100, seed=3)
    for row, i in enumerate(index):
        s = src.get(int(i), np.random.default_rng(0))
        for key in ("keypoints_2d", "keypoints_2d_target", "keypoint_visibility", "joints_3d", "keypoints_3d",
                    "camera"):
            np.testing.assert_allclose(b[key][row], s[key], atol=1e-6, err_msg=key)
        np.testing.assert_allclose(b["vertices"][row], s["vertices"][vidx], atol=1e-6)
        assert b["sequence"][row] == s["sequence"]
    assert (b["has_vertices"] == 1).all() and (b["has_image"] == 0).all()


def test_random_augmentation_keeps_exact_reprojection(shards, mirror):
    """Flip, shift and scale move input, target and camera together: the camera still projects the 3D keypoints
    onto the target 2D, and flipped meshes still carry their keypoints (mirror map)."""
    src = _source(shards, mirror, np.arange(13348), flip_prob=0.5, shift_px=20, scale_min=0.8, scale_max=1.2)
    index = np.arange(48)
    b = src.get_batch(index, index * 3 + 1, seed=11)
    cam, k3 = b["camera"], b["keypoints_3d"]
    proj = cam[:, None, :1] * (k3[..., :2] + cam[:, None, 1:])
    np.testing.assert_allclose(proj, b["keypoints_2d_target"], atol=1e-4)
    base = src.get_batch(index, index * 3 + 1, seed=11)
    np.testing.assert_array_equal(base["keypoints_2d"], b["keypoints_2d"])  # same (seed, position): same sample
    plain = _source(shards, mirror, np.arange(13348)).get_batch(index, index, seed=0)
    mirrored = plain["joints_3d"][:, SMPL24_FLIP] * [-1, 1, 1]
    flipped = np.all(np.abs(b["joints_3d"] - mirrored) < 1e-6, axis=(1, 2))
    assert 10 < flipped.sum() < 38
    np.testing.assert_array_equal(b["joints_3d"][~flipped], plain["joints_3d"][~flipped])
    # the mesh's left wrist region moves with the flipped joints: mean vertex ~ mean of mirrored original
    np.testing.assert_allclose(b["vertices"][flipped].mean(1), plain["vertices"][flipped].mean(1) * [-1, 1, 1],
                               atol=2e-3)


def test_a_sample_does_not_depend_on_its_batch(shards, mirror):
    src = _source(shards, mirror, None, flip_prob=0.5, shift_px=20, scale_min=0.9, scale_max=1.1, noise_px=2,
                  dropout=0.1)
    big = src.get_batch(np.array([3, 9, 27, 40]), np.array([10, 11, 12, 13]), seed=4)
    one = src.get_batch(np.array([27]), np.array([12]), seed=4)
    for key in ("keypoints_2d", "keypoints_2d_target", "joints_3d", "camera"):
        np.testing.assert_array_equal(big[key][2], one[key][0])
    other_seed = src.get_batch(np.array([27]), np.array([12]), seed=5)
    assert not np.array_equal(other_seed["keypoints_2d"], one["keypoints_2d"])
    assert "vertices" not in big and (big["has_vertices"] == 0).all()


def test_counter_uniform_is_uniform_and_keyed():
    pos = np.arange(200000)
    u = counter_uniform(1, pos, 1)[:, 0]
    assert 0 <= u.min() and u.max() < 1
    assert abs(u.mean() - 0.5) < 0.005 and abs(u.var() - 1 / 12) < 0.002
    hist = np.histogram(u, bins=20, range=(0, 1))[0]
    assert hist.min() > 0.95 * len(u) / 20
    assert np.corrcoef(u[:-1], u[1:])[0, 1] < 0.01
    assert not np.array_equal(counter_uniform(1, pos[:10], 2), counter_uniform(1, pos[:10], 1))
    np.testing.assert_array_equal(counter_uniform(1, pos[5:10], 3, 4), counter_uniform(1, pos, 3, 4)[5:10])


def test_mixed_dataset_batches_collate_like_samples(shards, mirror):
    """__getitems__ gives the trainer one block per batched source; evaluation keys stay per sample."""
    src = _source(shards, mirror, np.arange(10))
    ds = MixedDataset([src, src], names=["a", "b"])
    keys = [(0, 1, 0, 0), (1, 2, 1, 0), (0, 3, 2, 0)]
    items = ds.__getitems__(keys)
    assert all(isinstance(i, SampleBatch) for i in items) and [len(i["source"]) for i in items] == [2, 1]
    batch = collate(items)
    assert batch["keypoints_2d"].shape == (3, 17, 3) and batch["vertices"].shape == (3, 10, 3)
    assert sorted(batch["source"].tolist()) == [0, 0, 1]
    evals = ds.__getitems__([(0, 1, -1, 0), (1, 2, -1, 0)])
    assert all(not isinstance(i, SampleBatch) for i in evals)
    full = collate(evals)
    assert full["vertices"].shape == (2, 13348, 3)
    torch.testing.assert_close(full["joints_3d"][0], batch["joints_3d"][0])


def test_joints_only_shards_train_without_meshes(tmp_path, mirror):
    out = tmp_path / "joints_only"
    r = cli("generate", "--out", out, "--num-samples", 16, "--seed", 5, "--quiet", "vertices=none", timeout=300)
    assert r.returncode == 0, r.stderr
    src = _source(out, mirror, np.arange(10), flip_prob=0.5)
    b = src.get_batch(np.arange(16), np.arange(16), seed=0)
    assert "vertices" not in b and (b["has_vertices"] == 0).all() and b["joints_3d"].shape == (16, 24, 3)
