"""Loss masks follow from what each sample carries (MoCap, 2D-only image, full image sample)."""
from dataclasses import replace

import numpy as np
import pytest
import torch
from model_writers import random_model, write_npz

from train.data.collate import collate
from train.data.sample import make_sample
from train.model import get_config
from train.tasks.xformer_task import XFormerTask
from typed_config import to_dict

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def body_file(tmp_path_factory):
    return str(write_npz(tmp_path_factory.mktemp("body") / "body.npz", random_model(num_vertices=400, num_faces=800)))


@pytest.fixture(scope="module")
def task(body_file):
    torch.manual_seed(0)
    net = replace(get_config("small"), d_model=32, num_heads=2, gcn_hidden=32, gcn_blocks=1,
                  decoder_channels=(16, 16, 16))
    t = XFormerTask({"xformer": to_dict(net), "body_model": body_file, "keypoint_set": "smpl24"})
    t.model.train()
    return t


def _samples(task, rng):
    k, j, v = task.num_keypoints, task.num_joints, task.num_vertices
    kp = np.concatenate([rng.uniform(-0.8, 0.8, (k, 2)), np.ones((k, 1))], 1).astype(np.float32)
    mocap = make_sample(kp, kp[:, :2], joints_3d=rng.normal(0, 0.2, (j, 3)), vertices=rng.normal(0, 0.2, (v, 3)),
                        camera=[1.0, 0, 0])
    coco = make_sample(kp, kp[:, :2], keypoint_visibility=(rng.random(k) > 0.3).astype(np.float32),
                       image=rng.normal(0, 1, (3, 64, 64)))
    full = make_sample(kp, kp[:, :2], joints_3d=rng.normal(0, 0.2, (j, 3)), vertices=rng.normal(0, 0.2, (v, 3)),
                       camera=[1.0, 0, 0], image=rng.normal(0, 1, (3, 64, 64)))
    return {"mocap": mocap, "coco": coco, "full": full}


def _terms(task, samples):
    torch.manual_seed(0)
    batch = collate(samples)
    out = task.forward(task.model, batch)
    total, terms = task.loss(out, batch)
    return total, {k: float(v.detach()) for k, v in terms.items()}


def test_terms_present_per_sample_type(task):
    s = _samples(task, np.random.default_rng(0))
    _, mocap = _terms(task, [s["mocap"]])
    assert mocap["kp/joints"] > 0 and mocap["kp/vertices"] > 0 and mocap["kp/proj"] > 0
    assert mocap["map/heatmap"] == 0 and mocap["cons"] == 0          # no image: no L_map, no L_cons
    assert mocap.get("img/joints", 0) == 0
    _, coco = _terms(task, [s["coco"]])
    assert coco["kp/joints"] == 0 and coco["kp/vertices"] == 0       # 2D-only: no 3D terms
    assert coco["map/heatmap"] > 0 and coco["kp/proj"] > 0 and coco["img/proj"] > 0 and coco["cons"] > 0
    _, full = _terms(task, [s["full"]])
    for key in ("kp/joints", "kp/vertices", "img/joints", "img/vertices", "map/heatmap", "cons"):
        assert full[key] > 0, key


def test_missing_labels_neither_count_nor_dilute(task):
    rng = np.random.default_rng(1)
    s = _samples(task, rng)
    _, only_mocap = _terms(task, [s["mocap"]])
    _, mixed = _terms(task, [s["mocap"], s["coco"]])
    # the COCO sample has no 3D: the 3D terms are those of the MoCap sample alone (mask-sum normalised)
    for key in ("kp/joints", "kp/joints_reg", "kp/vertices"):
        assert mixed[key] == pytest.approx(only_mocap[key], rel=1e-4), key
    # garbage in an absent label changes nothing
    bad = dict(s["coco"])
    bad["joints_3d"] = np.full((task.num_joints, 3), 1e3, np.float32)
    bad["vertices"] = np.full((task.num_vertices, 3), -1e3, np.float32)
    _, mixed_bad = _terms(task, [s["mocap"], bad])
    assert mixed_bad == pytest.approx(mixed, rel=1e-5)
    # an invisible keypoint's 2D target does not count either
    hidden = dict(s["coco"])
    hidden["keypoints_2d_target"] = s["coco"]["keypoints_2d_target"].copy()
    hidden["keypoints_2d_target"][hidden["keypoint_visibility"] == 0] = 50.0
    _, h = _terms(task, [hidden])
    _, c = _terms(task, [s["coco"]])
    assert h["kp/proj"] == pytest.approx(c["kp/proj"], rel=1e-5)


def test_mocap_batch_does_not_touch_the_image_side(task):
    s = _samples(task, np.random.default_rng(2))
    task.model.zero_grad(set_to_none=True)
    total, _ = task.loss(task.forward(task.model, collate([s["mocap"], s["mocap"]])), collate([s["mocap"]] * 2))
    total.backward()
    back = [p.grad for n, p in task.model.named_parameters() if n.startswith("backbone.")]
    assert back and all(g is None or float(g.abs().sum()) == 0 for g in back)
    task.model.zero_grad(set_to_none=True)
