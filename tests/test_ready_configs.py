"""`small_mixed` (Ours-Small) starts from a `keypoint_mocap` run, as its header says: the shipped
`default` checkpoint (a keypoint_mocap model) initialises its keypoint side exactly, and on
keypoints alone the initialised model computes what the checkpoint's own network computes."""
import csv

import numpy as np
import pytest
import torch
from synth_helpers import cli, scratch, tmp_path  # noqa: F401  (fixtures)

from tools.cmd_train import resolve_config_path
from train.config import load_config
from train.engine.checkpoint import DEFAULT_CHECKPOINT
from train.model import keypoint_state_dict
from train.model.transfer import is_image_key
from train.tasks.spec import build_task, init_from_checkpoint, spec_from_config
from train.tasks.weights import load_task

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def shipped():
    return torch.load(DEFAULT_CHECKPOINT, map_location="cpu", weights_only=True)


@pytest.fixture(scope="module")
def small_mixed():
    """The small_mixed task built as `xformer train` builds it, before and after model.init_from."""
    cfg = load_config(resolve_config_path("small_mixed"))
    torch.manual_seed(0)
    task = build_task(spec_from_config(cfg))
    fresh = {k: v.clone() for k, v in task.model.state_dict().items()}
    loaded = init_from_checkpoint(task, str(DEFAULT_CHECKPOINT))
    task.model.eval()
    return task, fresh, loaded


def test_full_model_with_the_keypoint_mocap_branch(small_mixed, shipped):
    task, _, _ = small_mixed
    assert task.model.cfg.use_image and task.model.cfg.backbone == "mobilenet_v3_small"
    assert task.model.num_coarse == 54 and task.model.mesh_sizes[-1] == 54
    # only the image side differs from the checkpoint's network
    ours = {k: v for k, v in task.spec["xformer"].items() if k != "use_image"}
    theirs = {k: v for k, v in shipped["model_spec"]["xformer"].items() if k != "use_image"}
    assert ours == theirs


def test_every_keypoint_tensor_is_the_checkpoints(small_mixed, shipped):
    task, fresh, loaded = small_mixed
    own = task.model.state_dict()
    want = keypoint_state_dict(shipped["model"])
    assert set(loaded) == set(want) == set(keypoint_state_dict(own))
    for k, v in want.items():
        assert torch.equal(own[k], v), k
    # the checkpoint changed the keypoint side (not already equal by chance) and left the image side alone
    assert any(not torch.equal(fresh[k], v) for k, v in want.items())
    image_keys = [k for k in own if is_image_key(k)]
    assert any(k.startswith("backbone.") for k in image_keys) and any(k.startswith("img_head.") for k in image_keys)
    for k in image_keys:
        assert torch.equal(own[k], fresh[k]), k


def test_keypoint_forward_is_the_checkpoints_network(small_mixed):
    task, _, _ = small_mixed
    ref = load_task(str(DEFAULT_CHECKPOINT)).task.model  # the keypoint_mocap network, as `xformer eval` builds it
    assert not ref.cfg.use_image
    g = torch.Generator().manual_seed(3)
    kp = torch.rand(5, 17, 2, generator=g) * 1.2 - 0.6
    conf = torch.rand(5, 17, generator=g) * 0.7 + 0.3
    with torch.no_grad():
        got = task.model(keypoints=kp, keypoint_confidence=conf)
        want = ref(keypoints=kp, keypoint_confidence=conf)
    assert got.vertices.shape == want.vertices.shape == (5, ref.num_vertices, 3)
    assert float(want.joints.abs().max()) > 0.1  # a body, not zeros
    for a, b in ((got.joints, want.joints), (got.vertices, want.vertices), (got.camera, want.camera),
                 (got.kp.vertices[-1], want.kp.vertices[-1])):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=0)


def test_cli_run_starts_from_the_shipped_checkpoint(tmp_path, small_mixed, shipped):
    """`xformer train --config small_mixed model.init_from=...` on a few image + MoCap samples."""
    images, mocap, run = tmp_path / "images", tmp_path / "mocap", tmp_path / "run"
    for args in (["--out", images, "--num-samples", 4, "--seed", 5, "images=rgb", "crop.size=64"],
                 ["--out", mocap, "--num-samples", 8, "--seed", 6]):
        r = cli("generate", "--quiet", *args, timeout=300)
        if r.returncode != 0 and "render" in (r.stderr + r.stdout).lower():
            pytest.skip(f"no offscreen rendering here: {r.stderr.strip()[-200:]}")
        assert r.returncode == 0, r.stderr[-2000:]
    # lr 1e-6: two Adam steps move a weight by ~2e-6 at most, far less than init vs checkpoint
    r = cli("train", "--config", "small_mixed", "--data", f"images={images}:0.5", f"mocap={mocap}:0.5",
            "data.val={}", f"model.init_from={DEFAULT_CHECKPOINT}", "data.batch_size=4", "data.image_size=64",
            "data.num_workers=0", "train.max_steps=2", f"train.out_dir={run}", "train.val_every=0",
            "train.ckpt_every=0", "train.log_every=1", "train.progress=false", "optim.lr=1e-6", timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    # the summary names only what the run wrote (no validation: no best.pt, no val.csv)
    written = [line for line in r.stdout.splitlines() if line.startswith("written to")]
    assert written and "last.pt" in written[0] and "train.csv" in written[0]
    assert "best.pt" not in written[0] and "val.csv" not in written[0]
    rows = list(csv.DictReader(open(run / "train.csv")))
    assert len(rows) == 2 and all(np.isfinite(float(v)) for row in rows for v in row.values() if v)
    assert any(float(row["img/joints"]) > 0 for row in rows)  # the image branch ran
    state = torch.load(run / "checkpoints" / "last.pt", map_location="cpu", weights_only=True)["model"]
    task, fresh, _ = small_mixed
    params = {k for k, _ in task.model.named_parameters() if not is_image_key(k)}
    assert params
    for k in params:
        want = shipped["model"][k]
        assert float((state[k] - want).abs().max()) < 1e-5, k
    assert any(float((fresh[k] - shipped["model"][k]).abs().max()) > 1e-3 for k in params)


def test_init_from_a_checkpoint_that_does_not_fit_is_a_clear_error(tmp_path):
    """A keypoint_mocap checkpoint into a wider keypoint side: exit 2, the setting and the file named."""
    mocap = tmp_path / "mocap"
    assert cli("generate", "--quiet", "--out", mocap, "--num-samples", 4, "--seed", 6, timeout=300).returncode == 0
    r = cli("train", "--config", "keypoint_mocap", "--data", f"mocap={mocap}", "data.val={}",
            f"model.init_from={DEFAULT_CHECKPOINT}", "model.xformer.d_model=128", "train.max_steps=1",
            f"train.out_dir={tmp_path / 'run'}", "train.progress=false", timeout=300)
    assert r.returncode == 2, r.stdout[-2000:] + r.stderr[-2000:]
    assert "Traceback" not in r.stderr
    assert "model.init_from" in r.stderr and str(DEFAULT_CHECKPOINT) in r.stderr and "shape mismatch" in r.stderr
    assert not (tmp_path / "run" / "checkpoints").exists()
