"""`xformer generate --source cmu | motion-file` run as a user would (subprocesses), on real files."""
import filecmp
import json
import os

import h5py
import numpy as np
import pytest
from motion_set_helpers import CMU_FILE, npz_arrays, write_procedural_set
from synth_helpers import cli, scratch, tmp_path  # noqa: F401

from synth.motion.motion_file import read_motion_set
from tools.cli import main

FAST = ("--quiet", "vertices=none")


def _ok(r):
    assert r.returncode == 0, f"exit {r.returncode}\nstdout:\n{r.stdout}\nstderr:\n{r.stderr}"
    return r


def _shards(d):
    return sorted(os.path.join(d, n) for n in os.listdir(d) if n.startswith("shard-") and n.endswith(".h5"))


def test_cmu_split_holds_out_whole_subjects_and_clips():
    """test: every clip of the held-out subjects; val: clips of the others; no subject in train and test."""
    ms = read_motion_set(CMU_FILE)
    subjects = {s: {n.split("/")[0] for n, t in zip(ms.names, ms.split) if t == s} for s in ("train", "val", "test")}
    assert subjects["test"] == {"02", "08"}
    assert not subjects["test"] & (subjects["train"] | subjects["val"])
    assert subjects["val"] <= subjects["train"]
    names = {s: {n for n, t in zip(ms.names, ms.split) if t == s} for s in ("train", "val", "test")}
    assert not names["train"] & names["val"] and len(names["val"]) == 12 and len(names["test"]) == 21


@pytest.mark.parametrize("split", ["val", "test"])
def test_cmu_held_out_split_gives_only_its_clips(tmp_path, split):
    out = tmp_path / split
    _ok(cli("generate", "--source", "cmu", "--split", split, "--out", out, *FAST, "source.fps=2"))
    ms = read_motion_set(CMU_FILE)
    val = {n: k for n, k, s in zip(ms.names, ms.num_frames, ms.split) if s == split}
    seen = set()
    for p in _shards(out):
        with h5py.File(p, "r") as f:
            names = [s.decode() if isinstance(s, bytes) else str(s) for s in f["sources"][()]]
            sid, frame = f["source_id"][()], f["frame_index"][()]
            assert f.attrs["source_kind"] == "cmu"
        assert set(names) <= set(val), set(names) - set(val)
        for i, fr in zip(sid, frame):  # frame_index is a frame of the clip (30 fps)
            assert 0 <= fr < val[names[i]]
        seen |= set(names)
    assert seen == set(val)
    m = json.load(open(out / "manifest.json"))
    assert {s["name"] for s in m["sources"]} == set(val) and m["source"]["split"] == split
    assert m["source"]["file"] == "cmu_mb.npz" and len(m["source"]["sha256"]) == 64
    # 2 samples per second of every held-out clip
    expected = sum(int(np.ceil((k - 0.5) * 2 / 30)) for k in val.values())
    assert m["num_samples"] == expected


VARIETY = ("--source", "cmu", "--split", "train", "--num-samples", 700, "--seed", 4, *FAST, "source.fps=1",
           "samples_per_shard=90", "source.pose_variety.mirror=true", "source.pose_variety.perturbed_copies=1",
           "source.pose_variety.random_poses=150")


def test_identical_bytes_whatever_the_workers(tmp_path):
    a, b = tmp_path / "w1", tmp_path / "w2"
    _ok(cli("generate", "--out", a, "--workers", 1, *VARIETY))
    _ok(cli("generate", "--out", b, "--workers", 2, *VARIETY))
    names = sorted(n for n in os.listdir(a) if n.startswith("shard-") or n == "manifest.json")
    assert len(names) == 9  # 8 shards + manifest
    for n in names:
        assert filecmp.cmp(a / n, b / n, shallow=False), n
    m = json.load(open(a / "manifest.json"))
    used = [s["name"] for s in m["sources"] if s["samples"]]
    for part in ("~mirror", "~perturbed-1", "random-pose/"):  # the variety is in the data
        assert any(part in n for n in used), part
    ms = read_motion_set(CMU_FILE)
    val = {n for n, s in zip(ms.names, ms.split) if s == "val"}
    assert not any(s["name"].split("~")[0] in val for s in m["sources"])


def _main(capsys, *args):
    """The CLI in this process (its imports paid once): (exit code, stdout, stderr)."""
    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_motion_file_source_and_resume(tmp_path, capsys):
    path, clips = write_procedural_set(tmp_path / "p.npz", num=8)
    out = tmp_path / "out"
    args = ("generate", "--motion-file", path, "--out", out, *FAST, "source.fps=10", "samples_per_shard=40")
    assert _main(capsys, *args)[0] == 0
    first = {n: (out / n).read_bytes() for n in os.listdir(out) if n.startswith("shard-")}
    os.remove(out / sorted(first)[1])
    code, stdout, _ = _main(capsys, *args)         # a rerun writes the missing shard only
    assert code == 0 and "1 shard(s) written" in stdout
    assert {n: (out / n).read_bytes() for n in first} == first
    m = json.load(open(out / "manifest.json"))
    assert [s["name"] for s in m["sources"]] == [c.name for c in clips] and m["source"]["kind"] == "motion-file"


BAD = {  # case -> (change to the arrays, key the message names)
    "missing_key": (lambda z: z.pop("pose"), "pose"),
    "wrong_shape": (lambda z: z.update(pose=z["pose"][:, :66]), "pose"),
    "zero_frames": (lambda z: z.update(clip_offsets=np.concatenate([[0, 0], z["clip_offsets"][2:]])), "clip_offsets"),
    "fps_zero": (lambda z: z.update(clip_fps=np.zeros_like(z["clip_fps"])), "clip_fps"),
    "nan": (lambda z: z.update(trans=np.where(np.arange(len(z["trans"]))[:, None] == 7, np.nan, z["trans"])),
            "trans"),
}


def _bad_file(tmp_path, case):
    good, _ = write_procedural_set(tmp_path / "good.npz", num=4)
    z = npz_arrays(good)
    BAD[case][0](z)
    bad = str(tmp_path / f"{case}.npz")
    np.savez(bad, **z)
    return bad


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_motion_file_exits_2_naming_file_and_key(tmp_path, capsys, case):
    bad = _bad_file(tmp_path, case)
    code, _, err = _main(capsys, "generate", "--motion-file", bad, "--out", tmp_path / "out", *FAST)
    assert code == 2 and bad in err and f"'{BAD[case][1]}'" in err, err
    assert not any(n.startswith("shard-") for n in os.listdir(tmp_path / "out"))


def test_bad_motion_file_subprocess_no_traceback(tmp_path):
    bad = _bad_file(tmp_path, "nan")
    r = cli("generate", "--source", "motion-file", "--motion-file", bad, "--out", tmp_path / "out", *FAST)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.strip() == f"xformer generate: error: {bad}: key 'trans': expected finite values, found NaN " \
                               f"or inf in clip '01/01_01' at frame 7"


@pytest.mark.parametrize("args, needle", [
    (("--source", "motion-file"), "needs source.motion_file"),
    (("--source", "cmu", "--motion-file", "x.npz"), "cmu reads the shipped set"),
    (("source.pose_variety.mirror=true",), "option of the motion-file and cmu sources"),
])
def test_bad_arguments_exit_2(tmp_path, capsys, args, needle):
    flags = [a for a in args if "=" not in a]
    code, _, err = _main(capsys, "generate", "--out", tmp_path / "o", *flags, *FAST, *[a for a in args if "=" in a])
    assert code == 2 and needle in err, err
