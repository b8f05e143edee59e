"""A corpus of broken inputs, one case per way a file can be wrong, for every reader the CLI has: body model
files, AMASS and BVH motion, configs, checkpoints, shards and manifests, COCO files, keypoint JSON.  Every case must end
with exit code 2, an error naming the file and the problem, no traceback, and nothing written under a
final name.  The broken files are written here, from good ones (nothing broken is shipped).

The commands run in-process (``tools.cli.main``): an exception escaping it is the traceback a user would
see; tests/test_damaged_data.py and the other CLI tests run the same commands as subprocesses.
"""
import json
import os
import pickle
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from synth_helpers import scratch, tmp_path, write_model, write_smplh  # noqa: F401
from test_train_coco import write_coco

from tools.cli import main

ROOT = Path(__file__).resolve().parent.parent
BVH = ROOT / "tests" / "data" / "cmu_02_01_walk.bvh"
SHARD = 16


class _CreatesFile:
    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def _run(argv, capsys):
    capsys.readouterr()
    rc = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.fixture(scope="module")
def good(scratch):  # noqa: F811
    """Good inputs the broken ones are made from: a model, a shard dataset, a checkpoint, a COCO folder."""
    g = scratch / "good"
    g.mkdir()
    model = write_model(g / "model.npz")
    ds = g / "ds"
    rc = main(["generate", "--out", str(ds), "--num-samples", str(3 * SHARD), "--quiet", f"samples_per_shard={SHARD}",
               "source.procedural_sequences=3", "vertices=none"])
    assert rc == 0
    run = g / "run"
    rc = main(["train", "data.train.m.kind=memory", "data.train.m.num_samples=8", "data.batch_size=4",
               "train.max_steps=1", "train.val_every=0", "train.progress=false", f"train.out_dir={run}"])
    assert rc == 0
    return {"model": Path(model), "ds": ds, "ckpt": run / "checkpoints" / "last.pt", "coco": write_coco(g / "coco"),
            "dir": g}


# ---- the cases: name -> builder(good, folder) -> (argv, bad file, words of the message, paths that must not exist)

def _model_case(write):
    def build(g, d):
        bad = write(g, d)
        out = d / "out"
        return ["generate", "--out", out, "--num-samples", 4, "--quiet", f"body.model={bad}"], bad, out
    return build


def _npz_with(g, d, name, **changes):
    arrays = dict(np.load(g["model"]))
    arrays.update(changes)
    np.savez(d / name, **arrays)
    return d / name


def _model_truncated(g, d):
    b = g["model"].read_bytes()
    (d / "short.npz").write_bytes(b[: len(b) // 2])
    return d / "short.npz"


def _model_nan(g, d):
    v = np.load(g["model"])["v_template"].copy()
    v[3, 1] = np.nan
    return _npz_with(g, d, "nan.npz", v_template=v)


def _model_shape(g, d):
    w = np.load(g["model"])["weights"]
    return _npz_with(g, d, "shape.npz", weights=w[:, :23])


def _pickle(d, name, obj):
    with open(d / name, "wb") as f:
        pickle.dump(obj, f)
    return d / name


MODEL = {
    "model pkl with wrong keys": (_model_case(lambda g, d: _pickle(d, "keys.pkl", {"vertices": np.zeros((4, 3))})),
                                  ["missing key", "v_template"]),
    "model pkl not a dict": (_model_case(lambda g, d: _pickle(d, "list.pkl", [1, 2, 3])), ["expected a dict"]),
    "model pkl payload": (_model_case(
        lambda g, d: _pickle(d, "payload.pkl", {"v_template": _CreatesFile(d / "PWNED")})),
                          ["refused", "open"]),
    "model npz object payload": (_model_case(lambda g, d: _npz_with(
        g, d, "payload.npz", v_template=np.array([_CreatesFile(d / "PWNED")], dtype=object))), ["refused", "open"]),
    "model npz truncated": (_model_case(_model_truncated), ["cannot read model file"]),
    "model npz empty": (_model_case(lambda g, d: (d / "empty.npz").write_bytes(b"") and None or d / "empty.npz"),
                        ["cannot read model file"]),
    "model npz NaN": (_model_case(_model_nan), ["v_template", "NaN"]),
    "model npz wrong shape": (_model_case(_model_shape), ["weights", "should be"]),
}


def _amass_case(write):
    def build(g, d):
        root = d / "amass"
        bad = Path(write(root / "CMU" / "01" / "01_01_poses.npz"))
        out = d / "out"
        return ["generate", "--amass-root", root, "--out", out, "--strict", "--quiet", "--num-samples", 4,
                f"body.model={g['model']}", "vertices=none"], bad, out
    return build


def _amass_edit(**changes):
    def write(path):
        write_smplh(path, n=30)
        a = dict(np.load(path))
        for k, v in changes.items():
            if v is None:
                a.pop(k)
            else:
                a[k] = v(a) if callable(v) else v
        np.savez(path, **a)
        return path
    return write


def _garbage(path):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    Path(path).write_bytes(b"PK\x03\x04 not a zip archive" * 8)
    return path


AMASS = {
    "amass poses wrong shape": (_amass_case(_amass_edit(poses=lambda a: a["poses"][:, :99])), ["'poses' should be"]),
    "amass no poses key": (_amass_case(_amass_edit(poses=None)), ["no 'poses'"]),
    "amass zero frames": (_amass_case(_amass_edit(poses=lambda a: a["poses"][:0], trans=lambda a: a["trans"][:0])),
                          ["no frames"]),
    "amass frame rate 0": (_amass_case(_amass_edit(mocap_framerate=np.array(0.0))), ["frame rate"]),
    "amass NaN": (_amass_case(_amass_edit(poses=lambda a: np.where(np.arange(a["poses"].size).reshape(
        a["poses"].shape) == 40, np.nan, a["poses"]))), ["NaN"]),
    "amass not a zip": (_amass_case(_garbage), ["unreadable"]),
}


def _bvh_case(edit):
    def build(g, d):
        root = d / "bvh"
        root.mkdir()
        lines = BVH.read_text().splitlines()
        bad = root / "take.bvh"
        bad.write_text("\n".join(edit(lines)) + "\n")
        out = d / "out"
        return ["generate", "--bvh-root", root, "--out", out, "--strict", "--quiet", "--num-samples", 4,
                f"body.model={g['model']}", "vertices=none"], bad, out
    return build


def _motion_at(lines):
    return next(i for i, ln in enumerate(lines) if ln.strip() == "MOTION")


def _bad_value(lines):
    i = _motion_at(lines) + 5
    vals = lines[i].split()
    vals[4] = "abc"
    return lines[:i] + [" ".join(vals)] + lines[i + 1:]


BVH_CASES = {
    "bvh truncated in the hierarchy": (_bvh_case(lambda ls: ls[:40]), ["line", "truncated"]),
    "bvh truncated in the motion": (_bvh_case(lambda ls: ls[: _motion_at(ls) + 50]), ["line", "truncated"]),
    "bvh wrong channel count": (_bvh_case(lambda ls: ls[: _motion_at(ls) + 4] + [" ".join(ls[_motion_at(ls) + 4]
                                .split()[:-3])] + ls[_motion_at(ls) + 5:]), ["line", "values"]),
    "bvh non-numeric value": (_bvh_case(_bad_value), ["line", "expected a number", "abc"]),
}


def _config_case(cmd, text):
    def build(g, d):
        bad = d / "cfg.yaml"
        bad.write_text(text)
        out = d / "out"
        if cmd == "generate":
            return ["generate", "--config", bad, "--out", out, "--quiet"], bad, out
        return ["train", "--config", bad, f"train.out_dir={out}"], bad, out
    return build


CONFIGS = {
    "generate config bad YAML": (_config_case("generate", "seed: [1, 2\nnum_samples: 3\n"), ["YAML"]),
    "generate config unknown key": (_config_case("generate", "num_sample: 3\n"), ["num_sample", "num_samples"]),
    "generate config wrong type": (_config_case("generate", "num_samples: many\n"), ["num_samples"]),
    "train config bad YAML": (_config_case("train", "optim: {lr: 1e-3\n"), ["YAML"]),
    "train config unknown key": (_config_case("train", "optim:\n  lrr: 0.1\n"), ["optim.lrr", "optim.lr"]),
    "train config wrong type": (_config_case("train", "train:\n  max_steps: lots\n"), ["train.max_steps"]),
    "train config not a mapping": (_config_case("train", "- a\n- b\n"), ["mapping"]),
}


def _eval_ckpt_case(write):
    def build(g, d):
        bad = write(g, d)
        out = d / "e.json"
        return ["eval", bad, g["ds"], "--json", out], bad, out
    return build


def _resume_case(write, *overrides):
    def build(g, d):
        bad = write(g, d)
        out = d / "run"
        return ["train", "data.train.m.kind=memory", "data.train.m.num_samples=8", "data.batch_size=4",
                "train.max_steps=2", "train.progress=false", f"train.out_dir={out}", *overrides,
                "--resume", bad], bad, out
    return build


def _ckpt_bytes(fn, name):
    def write(g, d):
        (d / name).write_bytes(fn(g["ckpt"].read_bytes()))
        return d / name
    return write


def _ckpt_obj(obj, name):
    def write(g, d):
        torch.save(obj(g, d) if callable(obj) else obj, d / name)
        return d / name
    return write


def _mismatched_weights(g, d):
    ck = torch.load(g["ckpt"], weights_only=True)
    ck["model"] = {k: torch.zeros(v.shape[0] + 1) if v.ndim == 1 else v for k, v in ck["model"].items()}
    return ck


def _copy_ckpt(g, d):
    shutil.copy(g["ckpt"], d / "good.pt")
    return d / "good.pt"


CHECKPOINTS = {
    "checkpoint truncated (eval)": (_eval_ckpt_case(_ckpt_bytes(lambda b: b[: len(b) // 2], "half.pt")),
                                    ["cannot read checkpoint", "truncated"]),
    "checkpoint random bytes (eval)": (_eval_ckpt_case(_ckpt_bytes(lambda b: os.urandom(4096), "noise.pt")),
                                       ["cannot read checkpoint"]),
    "checkpoint empty (eval)": (_eval_ckpt_case(_ckpt_bytes(lambda b: b"", "empty.pt")), ["cannot read checkpoint"]),
    "checkpoint not a dict (eval)": (_eval_ckpt_case(_ckpt_obj([1, 2, 3], "list.pt")), ["not an xformer checkpoint"]),
    "checkpoint payload (eval)": (_eval_ckpt_case(_ckpt_obj(lambda g, d: {"model": {}, "x": _CreatesFile(d / "PWNED")},
                                                            "payload.pt")), ["refused", "open"]),
    "checkpoint without model_spec (eval)": (_eval_ckpt_case(_ckpt_obj({"model": {}}, "nospec.pt")), ["model_spec"]),
    "checkpoint weights of another network (eval)": (_eval_ckpt_case(_ckpt_obj(_mismatched_weights, "mixed.pt")),
                                                     ["different network", "shape mismatch"]),
    "checkpoint truncated (resume)": (_resume_case(_ckpt_bytes(lambda b: b[:1000], "half.pt")),
                                      ["cannot read checkpoint"]),
    "checkpoint of another model config (resume)": (_resume_case(_copy_ckpt, "model.xformer.gcn_hidden=64"),
                                                    ["different network", "shape mismatch"]),
    "checkpoint of another keypoint set (resume)": (_resume_case(_copy_ckpt, "model.keypoint_set=smpl24"),
                                                    ["different network", "mismatch"]),
    "checkpoint without training state (resume)": (_resume_case(_ckpt_obj(lambda g, d: {
        k: v for k, v in torch.load(g["ckpt"], weights_only=True).items() if k in ("model", "model_spec")},
        "weights.pt")), ["cannot resume", "optimizer"]),
}


def _shard_case(damage, cmd="eval", manifest=True):
    def build(g, d):
        ds = d / "ds"
        shutil.copytree(g["ds"], ds)
        if not manifest:
            os.remove(ds / "manifest.json")
        bad = damage(ds)
        if cmd == "eval":
            out = d / "e.json"
            return ["eval", g["ckpt"], f"mocap={ds}", "--json", out], bad, out
        if cmd == "train":
            out = d / "run"
            return ["train", "--data", f"mocap={ds}", "data.batch_size=4", "train.max_steps=1", "train.val_every=0",
                    f"train.out_dir={out}"], bad, out
        out = d / "out.png"
        return [cmd, ds, "--out", out], bad, out
    return build


def _truncated(ds):
    with open(ds / "shard-00001.h5", "r+b") as f:
        f.truncate(5000)
    return ds / "shard-00001.h5"


def _overwritten(ds):
    with open(ds / "shard-00001.h5", "r+b") as f:
        f.seek(3000)
        f.write(b"\0" * 64)
    return ds / "shard-00001.h5"


def _h5(edit):
    def damage(ds):
        with h5py.File(ds / "shard-00002.h5", "r+") as f:
            edit(f)
        return ds / "shard-00002.h5"
    return damage


def _set(name, fn):
    def edit(f):
        a = fn(f[name][()])
        del f[name]
        f.create_dataset(name, data=a)
    return edit


def _nan_at(a):
    a = a.copy()
    a[7, 2, 1] = np.inf
    return a


SHARDS = {
    "shard truncated": (_shard_case(_truncated), ["truncated"]),
    "shard overwritten, same size": (_shard_case(_overwritten), ["sha256", "does not match"]),
    "shard not HDF5": (_shard_case(lambda ds: (ds / "shard-00000.h5").write_bytes(b"text " * 100) and None
                                   or ds / "shard-00000.h5", manifest=False), ["not a readable HDF5 file"]),
    "shard missing dataset": (_shard_case(_h5(lambda f: f.__delitem__("keypoints_3d")), manifest=False),
                              ["missing dataset", "keypoints_3d"]),
    "shard wrong shape": (_shard_case(_h5(_set("joints_3d", lambda a: a[:, :20])), manifest=False),
                          ["joints_3d has shape", "expected"]),
    "shard NaN input": (_shard_case(_h5(_set("keypoints_3d", _nan_at)), manifest=False),
                        ["NaN or inf in keypoints_3d", "sample 7"]),
    "shard listed but missing": (_shard_case(lambda ds: os.remove(ds / "shard-00002.h5") or ds / "shard-00002.h5"),
                                 ["missing (listed in the manifest)"]),
    "manifest unreadable": (_shard_case(lambda ds: (ds / "manifest.json").write_text("{not json") and None
                                        or ds / "manifest.json"), ["unreadable manifest"]),
    "shard truncated (train)": (_shard_case(_truncated, "train"), ["truncated"]),
    "shard truncated (inspect)": (_shard_case(_truncated, "inspect"), ["truncated"]),
    "shard truncated (stats)": (_shard_case(_truncated, "stats"), ["truncated"]),
}


def _coco_case(edit):
    def build(g, d):
        root = d / "coco"
        shutil.copytree(g["coco"], root)
        jf = root / "annotations" / "person_keypoints_val2017.json"
        bad = edit(root, jf)
        out = d / "e.json"
        return ["eval", g["ckpt"], f"coco={root}", "--json", out], bad, out
    return build


def _coco_json(fn):
    def edit(root, jf):
        data = json.loads(jf.read_text())
        jf.write_text(fn(data))
        return jf
    return edit


def _ann(fn):
    def f(data):
        fn(data["annotations"][1])
        return json.dumps(data)
    return f


COCO = {
    "coco bad JSON": (_coco_case(_coco_json(lambda d: json.dumps(d)[:-40])), ["not a readable COCO json"]),
    "coco top level a list": (_coco_case(_coco_json(lambda d: json.dumps([d]))), ["top level is a list"]),
    "coco no annotations": (_coco_case(_coco_json(lambda d: json.dumps({"images": d["images"]}))),
                            ["no 'annotations'"]),
    "coco keypoints wrong length": (_coco_case(_coco_json(_ann(lambda a: a.__setitem__("keypoints", [1.0] * 50)))),
                                    ["annotation 1", "50 keypoint values"]),
    "coco NaN box": (_coco_case(_coco_json(_ann(lambda a: a["bbox"].__setitem__(2, float("nan"))))),
                     ["annotation 1", "NaN"]),
    "coco image missing": (_coco_case(lambda root, jf: os.remove(root / "val2017" / "000000000001.jpg")
                                      or root / "val2017" / "000000000001.jpg"), ["image not found"]),
}

def _keypoint_case(name, content):
    def build(g, d):
        bad = d / name
        bad.write_text(content if isinstance(content, str) else json.dumps(content))
        out = d / "pred"
        return ["predict", g["ckpt"], "--keypoints", bad, "--out", out, "--quiet"], bad, out
    return build


_KP = [100.0, 120.0, 0.9] * 17
KEYPOINT_FILES = {
    "keypoint JSON missing field": (_keypoint_case("results.json", [{"image_id": 1, "category_id": 1, "score": 0.9}]),
                                    ["[0].keypoints", "missing"]),
    "keypoint JSON wrong length": (_keypoint_case("results.json", [{"image_id": 1, "keypoints": _KP[:50]}]),
                                   ["expected 51 numbers", "found 50"]),
    "keypoint JSON non-numeric value": (_keypoint_case("results.json", [{"image_id": 1, "keypoints": _KP[:7] + ["x"]
                                                                          + _KP[8:]}]), ["[7]", "finite number"]),
    "keypoint JSON OpenPose wrong length": (_keypoint_case("000001_keypoints.json", {"people": [
        {"pose_keypoints_2d": [1.0] * 74}]}), ["pose_keypoints_2d", "found 74"]),
    "keypoint JSON bad syntax": (_keypoint_case("results.json", '[{"image_id": 1,'), ["not valid JSON"]),
}

CASES = {**MODEL, **AMASS, **BVH_CASES, **CONFIGS, **CHECKPOINTS, **SHARDS, **COCO, **KEYPOINT_FILES}


def test_corpus_size():
    assert len(CASES) == 58  # reported in docs/training.md


@pytest.mark.parametrize("name", list(CASES))
def test_broken_input(good, tmp_path, capsys, name):
    build, words = CASES[name]
    argv, bad, out = build(good, tmp_path)
    rc, stdout, stderr = _run(argv, capsys)  # an exception escaping main fails the test: that is the traceback
    assert rc == 2, (rc, stdout[-2000:], stderr[-2000:])
    # one line (generate may say what it scanned and list the files it skipped before it)
    lines = [ln for ln in stderr.strip().splitlines() if not ln.startswith(("skipped ", "checking "))]
    assert len(lines) == 1, stderr
    msg = lines[0]
    assert bad.name in msg, msg  # names the file
    for w in words:
        assert w in msg, (w, msg)  # and the problem
    assert not (tmp_path / "PWNED").exists()  # no payload ran
    if out.suffix:  # a result file
        assert not out.exists()
    elif out.exists():  # an output folder: nothing under a final name
        final = [p.name for p in out.iterdir() if p.name in ("manifest.json", "config.yaml", "checkpoints")
                 or p.name.startswith("shard-")]
        assert final == [], final
