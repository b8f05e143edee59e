"""Damaged data: every reader checks what it opens, names every bad file in one message (exit 2, nothing
done) or drops them with --skip-bad (saying how many samples went); a file that breaks during a run is
named with the sample, and training stops with a checkpoint."""
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from synth_helpers import cli, scratch, tmp_path  # noqa: F401 - folders pytest's pruning cannot remove mid-run
from test_train_coco import write_coco

from synth.shards.check import scan
from train.engine.checkpoint import load_checkpoint

ROOT = Path(__file__).resolve().parent.parent
ENV = dict(os.environ, PYTHONPATH=f"{ROOT}:{ROOT / 'tests'}", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
SHARD = 16  # samples per shard; 3 shards


@pytest.fixture(scope="module")
def dataset(scratch):  # noqa: F811
    out = scratch / "ds"
    r = cli("generate", "--out", out, "--num-samples", 3 * SHARD, "--quiet", f"samples_per_shard={SHARD}",
            "source.procedural_sequences=4")
    assert r.returncode == 0, r.stderr
    return out


@pytest.fixture(scope="module")
def run_dir(scratch, dataset):  # noqa: F811
    """A keypoint-only checkpoint (two steps) to evaluate with."""
    out = scratch / "run"
    r = _train(dataset, out, "train.max_steps=2")
    assert r.returncode == 0, r.stderr
    return out


def _train(data, out, *extra, val=None):
    args = ["train", "--config", "keypoint_mocap", "--data", f"mocap={data}", "--val", f"mocap={val or data}",
            f"train.out_dir={out}", "data.batch_size=8", "train.progress=false", "train.num_visualize=0",
            "train.val_every=0", *extra]
    return cli(*args)


def _copy(dataset, dst):
    shutil.copytree(dataset, dst)
    return dst


def _truncate(path, keep=20000):
    with open(path, "r+b") as f:
        f.truncate(keep)


def _poison_vertices(path):
    """Overwrite every stored vertex chunk with 0xFF bytes (float16 NaN), in place."""
    with h5py.File(path, "r") as f:
        ds = f["vertices"]
        chunks = [ds.id.get_chunk_info(i) for i in range(ds.id.get_num_chunks())]
        spans = [(c.byte_offset, c.size) for c in chunks]
    with open(path, "r+b") as f:
        for off, size in spans:
            f.seek(off)
            f.write(b"\xff" * size)


def _no_traceback(r):
    assert "Traceback" not in r.stderr, r.stderr[-3000:]


# ---- the start-up check, per kind of damage ----------------------------------------------------------

def _edit(path, fn):
    with h5py.File(path, "r+") as f:
        fn(f)


def _nan(f):
    a = f["keypoints_2d"][()]
    a[5, 3, 0] = np.nan
    f["keypoints_2d"][...] = a


def _reshape(f):
    del f["camera"]
    f.create_dataset("camera", data=np.zeros((SHARD, 2), np.float32))


DAMAGES = {
    "truncated": (lambda p: _truncate(p), True, r"truncated or changed: 20000 bytes, the manifest says \d+"),
    "same size, other bytes": (lambda p: open(p, "r+b").write(b"\0" * 64), True, r"sha256 \w+\.\.\. does not match"),
    "not HDF5": (lambda p: open(p, "wb").write(b"plain text, not a shard\n" * 40), False, "not a readable HDF5 file"),
    "missing dataset": (lambda p: _edit(p, lambda f: f.__delitem__("joints_3d")), False,
                        r"missing dataset\(s\) \['joints_3d'\]"),
    "wrong shape": (lambda p: _edit(p, _reshape), False, r"camera has shape \(16, 2\), expected \(16, 3\)"),
    "NaN input": (lambda p: _edit(p, _nan), False, r"NaN or inf in keypoints_2d \(1 sample\(s\), first: sample 5\)"),
    "deleted": (lambda p: os.remove(p), True, r"missing \(listed in the manifest\)"),
}


@pytest.mark.parametrize("kind", list(DAMAGES))
def test_scan_names_the_damage(dataset, tmp_path, kind):
    damage, with_manifest, reason = DAMAGES[kind]
    d = _copy(dataset, tmp_path / "d")
    if not with_manifest:  # content checks: without manifest sizes and hashes, the file itself is read
        os.remove(d / "manifest.json")
    damage(d / "shard-00001.h5")
    res = scan(d)
    assert [b.path for b in res.bad] == [str(d / "shard-00001.h5")]
    assert re.search(reason, res.bad[0].reason), res.bad[0].reason
    assert [p for p, _ in res.shards] == [str(d / "shard-00000.h5"), str(d / "shard-00002.h5")]
    assert res.num_samples == 2 * SHARD


def test_a_shard_of_another_keypoint_set_is_bad(dataset, tmp_path):
    d = _copy(dataset, tmp_path / "d")
    os.remove(d / "manifest.json")
    _edit(d / "shard-00002.h5", lambda f: f.attrs.__setitem__("keypoint_names", ["a", "b"]))
    assert "differ from the other shards'" in scan(d).bad[0].reason


# ---- eval, train, inspect, stats ---------------------------------------------------------------------

def test_eval_truncated_shard_with_and_without_skip_bad(dataset, run_dir, tmp_path):
    d = _copy(dataset, tmp_path / "d")
    _truncate(d / "shard-00001.h5")
    out = tmp_path / "e.json"
    r = cli("eval", run_dir, f"mocap={d}", "--json", out)
    assert r.returncode == 2 and "shard-00001.h5" in r.stderr and "truncated" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not out.exists()
    _no_traceback(r)
    r = cli("eval", run_dir, f"mocap={d}", "--json", out, "--skip-bad")
    assert r.returncode == 0, r.stderr
    assert "dropped 1 bad data file(s), 16 samples" in r.stderr and "shard-00001.h5" in r.stderr
    assert json.loads(out.read_text())["branches"]["kp"]["count"] == 2 * SHARD


def test_train_names_every_bad_file_in_one_message(dataset, tmp_path):
    train, val = _copy(dataset, tmp_path / "t"), _copy(dataset, tmp_path / "v")
    _truncate(train / "shard-00000.h5")
    _edit(val / "shard-00002.h5", _nan)  # changes the bytes: the sha256 check sees it
    out = tmp_path / "run"
    r = _train(train, out, "train.max_steps=2", val=val)
    assert r.returncode == 2, r.stderr
    _no_traceback(r)
    assert "2 bad data file(s), 32 samples" in r.stderr
    assert f"data.train.mocap: {train / 'shard-00000.h5'}: truncated" in r.stderr
    assert f"data.val.mocap: {val / 'shard-00002.h5'}: sha256" in r.stderr
    assert not out.exists()  # nothing written
    r = _train(train, out, "train.max_steps=2", "--skip-bad", val=val)
    assert r.returncode == 0, r.stderr
    assert "--skip-bad: dropped 2 bad data file(s), 32 samples" in r.stderr
    assert load_checkpoint(out / "checkpoints" / "last.pt")["step"] == 2


def test_inspect_and_stats(dataset, tmp_path):
    d = _copy(dataset, tmp_path / "d")
    _truncate(d / "shard-00002.h5")
    for cmd in ("inspect", "stats"):
        png = tmp_path / f"{cmd}.png"
        r = cli(cmd, d, "--out", png)
        assert r.returncode == 2 and "shard-00002.h5: truncated" in r.stderr and not png.exists(), r.stderr
        _no_traceback(r)
        r = cli(cmd, d, "--out", png, "--skip-bad")
        assert r.returncode == 0 and "shard-00002.h5" in r.stderr and png.exists(), r.stderr
    assert "samples: 32" in r.stdout  # stats counted the good shards only


# ---- a file that breaks while a run reads it ----------------------------------------------------------

def _popen_train(args):
    return subprocess.Popen([sys.executable, "-m", "tools.cli", "train", *map(str, args)], cwd=ROOT, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _rows(p):
    return max(0, len(p.read_text().strip().splitlines()) - 1) if p.exists() else 0


def _break_during_run(args, out, breaker):
    """Start a training, run ``breaker()`` once it has logged 3 steps; (exit code, stderr)."""
    p = _popen_train(args)
    try:
        deadline = time.time() + 240
        while _rows(out / "train.csv") < 3 and p.poll() is None and time.time() < deadline:
            time.sleep(0.02)
        assert p.poll() is None, p.communicate()[1][-2000:]
        breaker()
        _, err = p.communicate(timeout=240)
    finally:
        if p.poll() is None:
            p.send_signal(signal.SIGKILL)
    return p.returncode, err


STUB = ["model.name=python", "model.factory=train_stubs:slow_stub_task", "model.args={delay: 0.03}",
        "data.batch_size=4", "data.num_workers=2", "train.max_steps=3000", "train.log_every=1",
        "train.ckpt_every=1000", "train.progress=false", "train.num_visualize=0"]


def test_shard_breaking_during_training_is_named_at_validation(dataset, tmp_path):
    val = _copy(dataset, tmp_path / "v")
    out = tmp_path / "run"
    rc, err = _break_during_run(STUB + ["data.train.m.kind=memory", "data.train.m.num_samples=64",
                                        f"data.val.mocap.path={val}", "data.val.mocap.kind=mocap", "train.val_every=20",
                                        f"train.out_dir={out}"],
                                out, lambda: _poison_vertices(val / "shard-00001.h5"))  # validation at step 20 reads it
    assert rc == 2, err
    assert "Traceback" not in err
    assert f"{val / 'shard-00001.h5'}: sample " in err and "NaN or inf in vertices" in err
    assert "checkpoint at step 20" in err and load_checkpoint(out / "checkpoints" / "last.pt")["step"] == 20


def test_image_breaking_during_training_stops_with_a_checkpoint(tmp_path):
    coco = write_coco(tmp_path / "coco", n_images=4)
    out = tmp_path / "run"
    def overwrite_images():
        for img in (coco / "val2017").iterdir():
            img.write_bytes(b"not a JPEG any more")

    rc, err = _break_during_run(STUB + ["data.train.m.kind=memory", "data.train.m.num_samples=64",
                                        "data.train.m.weight=0.5", f"data.train.coco.path={coco}",
                                        "data.train.coco.weight=0.5", "data.image_size=32", "train.val_every=0",
                                        f"train.out_dir={out}"], out, overwrite_images)
    assert rc == 2, err
    assert "Traceback" not in err
    assert str(coco / "val2017") in err and "of source 'coco' cannot be read" in err
    step = load_checkpoint(out / "checkpoints" / "last.pt")["step"]
    assert step >= 3 and f"checkpoint at step {step}" in err
