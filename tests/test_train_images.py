"""Image shards (`xformer generate images=rgb`) as a source, and a short mixed image + MoCap run."""
import csv
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from train.config import load_config
from train.data.build import detect_kind
from train.data.shard_source import ImageShardSource
from train.engine.launch import prepare
from train.engine.trainer import Trainer

ROOT = Path(__file__).resolve().parent.parent
torch.set_num_threads(1)


def _generate(out, *extra):
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1", PYOPENGL_PLATFORM="egl")
    r = subprocess.run([sys.executable, "-m", "tools.cli", "generate", "--out", str(out), "--quiet", *extra],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    if r.returncode != 0 and "render" in (r.stderr + r.stdout).lower():
        pytest.skip(f"no offscreen rendering here: {r.stderr.strip()[-200:]}")
    assert r.returncode == 0, r.stderr
    return out


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    d = tmp_path_factory.mktemp("mixed")
    return {"images": _generate(d / "images", "--num-samples", "8", "--seed", "5", "images=rgb", "crop.size=96"),
            "mocap": _generate(d / "mocap", "--num-samples", "16", "--seed", "6")}


def test_image_shard_source(data):
    assert detect_kind(str(data["images"])) == "images" and detect_kind(str(data["mocap"])) == "mocap"
    src = ImageShardSource(data["images"], image_size=64)
    s = src.get(0)
    assert s["image"].shape == (3, 64, 64) and s["image"].dtype == np.float32 and s["image"].std() > 0.1
    assert s["has_image"] == 1 and s["has_3d"] == 1 and s["has_vertices"] == 1
    cam = s["camera"]  # labels stay in the normalised frame whatever the resize
    np.testing.assert_allclose(cam[0] * (s["keypoints_3d"][:, :2] + cam[1:]), s["keypoints_2d_target"], atol=1e-4)
    with pytest.raises(ValueError, match="image shard"):
        ImageShardSource(data["mocap"])


def test_short_mixed_run_trains_both_branches(data, tmp_path):
    cfg = load_config(None, [
        "model.name=small", "model.xformer={d_model: 32, num_heads: 2, gcn_hidden: 32, gcn_blocks: 1}",
        "data.batch_size=4", "data.image_size=64", "train.max_steps=3", f"train.out_dir={tmp_path}",
        "train.val_every=0", "train.ckpt_every=0", "train.log_every=1", "train.progress=false",
        "optim.lr=1e-3"], [f"images={data['images']}:0.5", f"mocap={data['mocap']}:0.5"])
    task, train_data, _ = prepare(cfg)
    out = Trainer(cfg, task, train_data).fit()
    assert out["step"] == 3
    rows = list(csv.DictReader(open(tmp_path / "train.csv")))
    last = {k: float(v) for k, v in rows[-1].items()}
    assert all(np.isfinite(list(last.values())))
    for key in ("map/heatmap", "kp/joints", "img/joints", "img/vertices", "cons"):
        assert any(float(r[key]) > 0 for r in rows), key
