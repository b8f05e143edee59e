"""`xformer generate --source bvh` run as a user would: bad files skipped and listed, --strict,
frame numbers, identical bytes for any workers and job partition, resume, YAML skeleton maps."""
import filecmp
import json
import os
import shutil

import h5py
import numpy as np
import pytest
from bvh_tools import CMU_CLIP, RIG_NAMES, smpl_motion, tpose_frames, tpose_rig, write_bvh, yaml_map
from synth_helpers import cli, expected_count, scratch, tmp_path  # noqa: F401

from synth.motion.bvh import load_bvh_smpl
from synth.motion.bvh.retarget import open_rest_joints
from synth.shards.reader import ShardDataset

GEN = ["--seed", 3, "--quiet", "source.fps=30", "samples_per_shard=25", "vertices=none"]
BAD = {"bad/empty.bvh": "line 1: empty file", "bad/nan.bvh": "line 194: frame 6 contains NaN",
       "bad/trunc_hierarchy.bvh": "line 60: file ends inside the hierarchy",
       "bad/trunc_motion.bvh": "line 250: file ends after 63 of 241 frames"}


def _ok(r):
    assert r.returncode == 0, f"exit {r.returncode}\nstdout:\n{r.stdout}\nstderr:\n{r.stderr}"
    return r


@pytest.fixture(scope="module")
def bvh_root(scratch):
    root = scratch / "bvh"
    lines = open(CMU_CLIP).read().split("\n")
    (root / "a").mkdir(parents=True)
    (root / "b").mkdir()
    (root / "bad").mkdir()
    shutil.copy(CMU_CLIP, root / "a" / "walk.bvh")
    head = lines[:185] + ["Frames: 120", lines[186]] + lines[188:308]  # no T-pose frame: numbered from 0
    (root / "b" / "walk_cut.bvh").write_text("\n".join(head) + "\n")
    (root / "bad" / "empty.bvh").write_text("")
    (root / "bad" / "trunc_hierarchy.bvh").write_text("\n".join(lines[:60]))
    (root / "bad" / "trunc_motion.bvh").write_text("\n".join(lines[:249] + [lines[249][:200]]))
    nan = list(lines)
    v = nan[193].split()
    v[40] = "nan"
    nan[193] = " ".join(v)
    (root / "bad" / "nan.bvh").write_text("\n".join(nan))
    return root


@pytest.fixture(scope="module")
def reference(scratch, bvh_root):
    out = scratch / "ref"
    r = _ok(cli("generate", "--source", "bvh", "--bvh-root", bvh_root, "--out", out, "--workers", 1, *GEN))
    return out, r


def _shards(d):
    return sorted(n for n in os.listdir(d) if n.startswith("shard-") or n == "manifest.json")


def _same_dataset(a, b):
    assert _shards(a) == _shards(b) and len(_shards(a)) > 3
    for n in _shards(a):
        assert filecmp.cmp(os.path.join(a, n), os.path.join(b, n), shallow=False), n


def test_bad_files_skipped_listed_and_frames_numbered(reference, bvh_root):
    out, r = reference
    man = json.loads((out / "manifest.json").read_text())
    skipped = {s["path"]: s["reason"] for s in man["skipped"]}
    assert set(skipped) == set(BAD)
    for path, words in BAD.items():
        assert skipped[path].startswith(words), skipped[path]
        assert f"skipped {bvh_root / path}: {words}" in r.stderr
    counts = {s["name"]: s["samples"] for s in man["sources"]}
    assert counts == {"a/walk.bvh": expected_count(240, 120.0, 30), "b/walk_cut.bvh": expected_count(120, 120.0, 30)}
    assert man["source"]["kind"] == "bvh" and man["config"]["source"]["bvh_skeleton"] == "auto"
    ds = ShardDataset(out)
    frames = {}
    for i in range(len(ds)):
        s = ds[i]
        frames.setdefault(s["source"], []).append(int(s["frame_index"]))
    assert frames["a/walk.bvh"] == list(range(1, 241, 4))   # the file's own numbers: T-pose frame 0 dropped
    assert frames["b/walk_cut.bvh"] == list(range(0, 120, 4))
    # the shards hold the retargeted body pose (the root is turned to face the camera)
    m = load_bvh_smpl(bvh_root / "a" / "walk.bvh")
    with h5py.File(out / "shard-00000.h5", "r") as f:
        np.testing.assert_array_equal(f["pose"][:25, 3:], m.pose[np.arange(0, 100, 4), 3:])
        assert f.attrs["source_kind"] == "bvh"
    assert "OK" in _ok(cli("verify", out)).stdout


def test_strict_exits_2_naming_file_and_line(tmp_path, bvh_root):
    r = cli("generate", "--source", "bvh", "--bvh-root", bvh_root, "--out", tmp_path / "s", "--strict", *GEN)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "--strict" in r.stderr and "bad/empty.bvh: line 1: empty file" in r.stderr


def test_identical_bytes_for_any_workers_and_jobs_and_resume(tmp_path, reference, bvh_root):
    ref, _ = reference
    w2 = tmp_path / "w2"
    _ok(cli("generate", "--source", "bvh", "--bvh-root", bvh_root, "--out", w2, "--workers", 2, *GEN))
    _same_dataset(ref, w2)
    jobs = tmp_path / "jobs"
    for i in range(2):
        _ok(cli("generate", "--source", "bvh", "--bvh-root", bvh_root, "--out", jobs, "--job-index", i,
                "--job-count", 2, *GEN))
    _ok(cli("merge", jobs))
    _same_dataset(ref, jobs)
    os.remove(w2 / "shard-00001.h5")  # a lost shard: the rerun makes exactly that one again
    loud = [a for a in GEN if a != "--quiet"]  # "resuming" is a note (INFO): --quiet leaves it out
    r = _ok(cli("generate", "--source", "bvh", "--bvh-root", bvh_root, "--out", w2, *loud))
    assert "resuming" in r.stderr and "1 shard(s) written" in r.stdout
    _same_dataset(ref, w2)


def test_yaml_skeleton_map_from_the_command_line(tmp_path):
    rest = open_rest_joints()
    root = tmp_path / "rigs"
    root.mkdir()
    for k in range(2):
        local, trans = smpl_motion(45, seed=k)
        write_bvh(root / f"take{k}.bvh", tpose_rig(rest, 0.01, seed=k), *tpose_frames(local, trans, rest, 0.01))
    smap = yaml_map(tmp_path / "rig.yaml", RIG_NAMES, units=0.01)
    out = tmp_path / "out"
    _ok(cli("generate", "--bvh-root", root, "--out", out, *GEN, f"source.bvh_skeleton={smap}"))  # --bvh-root alone: bvh
    man = json.loads((out / "manifest.json").read_text())
    assert man["skipped"] == [] and [s["samples"] for s in man["sources"]] == [45, 45]
    assert man["config"]["source"]["bvh_skeleton"] == str(smap)
    bad = tmp_path / "bad.yaml"
    bad.write_text("joints:\n  pelvis: Root_M\n  L_elbo: Elbow_L\n")
    r = cli("generate", "--bvh-root", root, "--out", tmp_path / "o2", *GEN, f"source.bvh_skeleton={bad}")
    assert r.returncode == 2 and f"{bad}: key 'joints.L_elbo': not an SMPL joint" in r.stderr
    r = cli("generate", "--bvh-root", root, "--out", tmp_path / "o3", *GEN, "source.bvh_skeleton=cmu-maya")
    assert r.returncode == 2 and "source.bvh_skeleton must be one of auto, cmu-mb" in r.stderr
