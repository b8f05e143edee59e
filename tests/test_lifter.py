"""The MLP lifter peer (train.model.lifter, train.tasks.lifter_task) and the keypoint normalisation it shares."""
import json

import numpy as np
import pytest
import torch
from synth_helpers import cli
from train_stubs import model_spec_for

from train.engine.checkpoint import save_checkpoint
from train.model.keypoint_norm import camera_from_normalized, normalize_keypoints
from train.tasks.spec import build_task

torch.set_num_threads(1)
SPEC = model_spec_for({"name": "mlp-lifter", "lifter": {"width": 64, "num_blocks": 1}})


def test_normalisation_is_exactly_undone_by_the_camera():
    """x = s (X + t) in crop coordinates <=> x' = s' (X + t') after centring and scaling."""
    g = torch.Generator().manual_seed(0)
    X = torch.randn(5, 17, 3, generator=g) * 0.4
    cam = torch.stack([torch.rand(5, generator=g) + 0.5, torch.randn(5, generator=g) * 0.1,
                       torch.randn(5, generator=g) * 0.1], 1)
    x = cam[:, None, :1] * (X[..., :2] + cam[:, None, 1:])
    conf = (torch.rand(5, 17, generator=g) > 0.2).float()
    xn, c, r = normalize_keypoints(x, conf)
    seen = conf > 0
    assert torch.allclose((xn * conf[..., None]).sum(1), torch.zeros(5, 2), atol=1e-5)  # centred
    assert torch.allclose(((xn ** 2).sum(-1) * conf).sum(1) / conf.sum(1), torch.ones(5), atol=1e-4)  # RMS 1
    assert (xn[~seen] == 0).all()
    cam_n = torch.cat([cam[:, :1] / r[:, None], cam[:, 1:] - c / cam[:, :1]], 1)  # the camera in that frame
    torch.testing.assert_close(cam_n[:, None, :1] * (X[..., :2] + cam_n[:, None, 1:]) * seen[..., None],
                               xn, atol=1e-5, rtol=0)
    torch.testing.assert_close(camera_from_normalized(cam_n, c, r), cam, atol=1e-5, rtol=0)
    empty, c0, r0 = normalize_keypoints(x[:1], torch.zeros(1, 17))
    assert (empty == 0).all() and (c0 == 0).all() and (r0 == 1).all()


def test_normalisation_matches_the_weighted_formula():
    """c = sum w x / sum w, r = sqrt(sum w |x - c|^2 / sum w), written per row in float64, for
    confidences with zeros, negatives (weight 0) and a row with none; float32 to rounding."""
    g = torch.Generator().manual_seed(3)
    x = torch.randn(6, 17, 2, generator=g)
    conf = torch.rand(6, 17, generator=g) * 1.5 - 0.3          # some negative: no weight
    conf[2] = 0.0
    xn, c, r = normalize_keypoints(x, conf)
    for i in range(6):
        w = conf[i].double().clamp_min(0)
        xi = x[i].double()
        if w.sum() == 0:
            ci, ri = torch.zeros(2, dtype=torch.float64), torch.ones((), dtype=torch.float64)
        else:
            ci = (w[:, None] * xi).sum(0) / w.sum()
            ri = ((w * ((xi - ci) ** 2).sum(1)).sum() / w.sum()).sqrt().clamp_min(1e-3)
        want = (xi - ci) / ri * (w > 0)[:, None]
        torch.testing.assert_close(c[i].double(), ci, atol=1e-6, rtol=0)
        torch.testing.assert_close(r[i].double(), ri, atol=1e-6, rtol=1e-6)
        torch.testing.assert_close(xn[i].double(), want, atol=1e-5, rtol=0)


def test_lifter_shapes_and_root():
    task = build_task(SPEC)
    task.model.eval()
    out = task.forward(task.model, {"keypoints_2d": torch.randn(4, 17, 3)})
    assert out.shape == (4, 24, 3)
    assert torch.all(out[:, 0] == 0)
    pred = task.predictions(out)["kp"]
    assert pred["vertices"] is None and pred["joints"] is out
    assert task.vertex_index is None and task.flip_maps.joints[1] == 2
    full = build_task(dict(SPEC, lifter={}))
    assert sum(p.numel() for p in full.model.parameters()) == 4_335_688  # Martinez et al.: ~4.3 M


def test_lifter_fits_a_fixed_batch():
    task = build_task(SPEC)
    g = torch.Generator().manual_seed(1)
    kp = torch.cat([torch.rand(32, 17, 2, generator=g) * 2 - 1, torch.ones(32, 17, 1)], -1)
    joints = torch.randn(32, 24, 3, generator=g) * 0.3
    joints = joints - joints[:, :1]
    batch = {"keypoints_2d": kp, "joints_3d": joints, "has_3d": torch.ones(32)}
    opt = torch.optim.Adam(task.model.parameters(), 3e-3)
    losses = []
    for _ in range(150):
        loss, terms = task.loss(task.forward(task.model, batch), batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(terms["kp/joints"].detach()))
    assert losses[-1] < 0.3 * losses[0]


@pytest.fixture(scope="module")
def shards(tmp_path_factory):
    out = tmp_path_factory.mktemp("lifter") / "mocap"
    r = cli("generate", "--out", out, "--num-samples", 8, "--seed", 3, "--quiet", "samples_per_shard=8", timeout=300)
    assert r.returncode == 0, r.stderr
    return out


def test_eval_of_a_checkpoint_that_predicts_the_truth_is_zero(shards, tmp_path):
    """Output weights 0 and bias = the first sample's joints: `xformer eval` on that sample gives 0 mm."""
    from synth.shards.reader import ShardDataset

    truth = ShardDataset(shards)[0]["joints_3d"].astype(np.float32)
    truth = truth - truth[:1]
    task = build_task(SPEC)
    with torch.no_grad():
        task.model.output.weight.zero_()
        task.model.output.bias.copy_(torch.from_numpy(truth.ravel()))
    ck = save_checkpoint(tmp_path / "truth.pt", {"model": task.model.state_dict(), "model_spec": SPEC, "step": 0})
    out = tmp_path / "eval.json"
    r = cli("eval", ck, f"mocap={shards}", "--json", out, "--max-samples", 1, timeout=300)
    assert r.returncode == 0, r.stderr
    res = json.loads(out.read_text())["branches"]["kp"]
    assert res["count"] == 1
    assert res["mpjpe"] == pytest.approx(0, abs=1e-3) and res["pa_mpjpe"] == pytest.approx(0, abs=1e-3)
    assert res.get("pve") is None


def test_unlabelled_joints_are_masked_not_nan():
    task = build_task(SPEC)
    joints = torch.randn(4, 24, 3) * 0.3
    batch = {"keypoints_2d": torch.rand(4, 17, 3), "joints_3d": joints.clone(), "has_3d": torch.ones(4)}
    batch["joints_3d"][1, 5] = float("nan")  # a joint the file does not label
    pred = task.forward(task.model, batch)
    loss, _ = task.loss(pred, batch)
    assert torch.isfinite(loss)
    gt = joints - joints[:, :1]
    err = (pred - gt).abs().sum(-1)                       # (B, J) L1 over x, y, z
    keep = torch.ones(4, 24)
    keep[1, 5] = 0
    expected = 1000 * (err * keep).sum() / (keep.sum() * 3)  # the mean over the labelled joints only
    torch.testing.assert_close(loss, expected)
