"""MoCap shards (written by `xformer generate`) as a training source, and `xformer eval` on them."""
import json

import numpy as np
import pytest
import torch
from synth_helpers import cli

from smpl_layer.keypoints import COCO17_FLIP, SMPL24_FLIP
from train.config import AugmentConfig
from train.data.augment import FlipMaps
from train.data.sample import camera_normalized_to_pixels
from train.data.shard_source import MocapSource
from train.engine.checkpoint import save_checkpoint

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def shards(tmp_path_factory):
    out = tmp_path_factory.mktemp("shards") / "mocap"
    r = cli("generate", "--out", out, "--num-samples", 40, "--seed", 3, "--quiet", "samples_per_shard=16",
            "noise.dropout_prob=0.2", "noise.std_px=2", timeout=300)
    assert r.returncode == 0, r.stderr
    return out


def test_mocap_source_normalises_consistently(shards):
    src = MocapSource(shards)
    assert len(src) == 40 and src.crop_size == 224
    s = src.get(5)
    assert s["has_image"] == 0 and s["has_3d"] == 1 and s["has_vertices"] == 1 and s["has_2d"] == 1
    assert s["vertices"].dtype == np.float32 and s["joints_3d"].shape == (24, 3)
    # target 2D = weak-perspective projection of the 3D keypoints in normalised coordinates
    cam = s["camera"]
    proj = cam[0] * (s["keypoints_3d"][:, :2] + cam[1:])
    np.testing.assert_allclose(proj, s["keypoints_2d_target"], atol=1e-4)
    np.testing.assert_allclose(camera_normalized_to_pixels(cam, 224), src.ds[5]["camera"], rtol=1e-5)
    # dropped input keypoints are zeros with confidence 0; the others are in [-1.5, 1.5]
    kp = np.stack([src.get(i)["keypoints_2d"] for i in range(len(src))])
    assert (kp[..., 2] == 0).any() and np.all(kp[kp[..., 2] == 0] == 0)
    assert np.abs(kp[..., :2]).max() < 1.5
    clean = MocapSource(shards, clean_input=True).get(5)
    np.testing.assert_array_equal(clean["keypoints_2d"][:, :2], s["keypoints_2d_target"])
    assert MocapSource(shards, max_samples=7).__len__() == 7


def test_flip_and_jitter_keep_the_sample_consistent(shards):
    aug = AugmentConfig(flip_prob=1.0, shift_px=20, scale_min=0.9, scale_max=1.1)
    src = MocapSource(shards, augment=aug, flip_maps=FlipMaps(COCO17_FLIP, SMPL24_FLIP, None))
    base = MocapSource(shards).get(3)
    s = src.get(3, np.random.default_rng(0))
    cam = s["camera"]
    np.testing.assert_allclose(cam[0] * (s["keypoints_3d"][:, :2] + cam[1:]), s["keypoints_2d_target"], atol=1e-4)
    np.testing.assert_allclose(s["joints_3d"][1], base["joints_3d"][2] * [-1, 1, 1], atol=1e-6)  # L_hip <- R_hip
    assert s["has_vertices"] == 0 and "vertices" not in s  # no mirror map given: the mesh is dropped


def test_start_up_check_against_the_network(shards):
    with pytest.raises(ValueError, match="keypoints"):
        MocapSource(shards, expect={"num_keypoints": 24})
    with pytest.raises(ValueError, match="vertices"):
        MocapSource(shards, expect={"num_vertices": 6890})


def test_eval_of_a_ground_truth_checkpoint_is_zero(shards, tmp_path):
    from tools.cli import main

    spec = {"kind": "python", "factory": "train_stubs:oracle_task", "args": {"path": str(shards)}}
    from train.tasks.spec import build_task

    task = build_task(spec)
    ck = save_checkpoint(tmp_path / "oracle.pt", {"model": task.model.state_dict(), "model_spec": spec, "step": 0})
    out = tmp_path / "eval.json"
    assert main(["eval", str(ck), f"mocap={shards}", "--json", str(out), "--per-sequence"]) == 2  # a Python factory
    assert main(["eval", str(ck), f"mocap={shards}", "--json", str(out), "--per-sequence", "--trust-checkpoint"]) == 0
    res = json.loads(out.read_text())
    for branch in ("kp", "fused"):
        assert res["branches"][branch]["mpjpe"] == pytest.approx(0, abs=1e-3)
        assert res["branches"][branch]["pa_mpjpe"] == pytest.approx(0, abs=1e-3)
        assert res["branches"][branch]["pve"] == pytest.approx(0, abs=1e-3)
        assert res["branches"][branch]["count"] == 40
    assert res["sources"]["mocap"]["fused"]["mpjpe"] == pytest.approx(0, abs=1e-3)
    assert len(res["sequences"]["fused/mpjpe"]) >= 1


def test_workers_open_their_own_files_and_give_the_same_batches(shards):
    from train.data.collate import collate
    from train.data.mixing import MixedDataset, MixturePlan, MixtureSampler

    ds = MixedDataset([MocapSource(shards, augment=AugmentConfig(noise_px=1.0))], ["mocap"])
    plan = MixturePlan(ds.sizes, [1.0], 40, seed=0)

    def run(workers):
        loader = torch.utils.data.DataLoader(ds, batch_size=8, sampler=MixtureSampler(plan, num_samples=32),
                                             collate_fn=collate, num_workers=workers)
        return torch.cat([b["keypoints_2d"] for b in loader])

    assert ds.sources[0].ds._handles == {}  # nothing opened in the parent beyond metadata reads
    assert torch.equal(run(0), run(2))
