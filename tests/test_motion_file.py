"""Motion-set files: round trip, float16 precision, bad files, clip-level splits, the shipped CMU set."""
import json
import os
import re

import numpy as np
import pytest
from motion_set_helpers import ACKNOWLEDGEMENT, CMU_FILE, npz_arrays, write_procedural_set
from synth_helpers import scratch, tmp_path  # noqa: F401

from smpl_layer import BodyModel
from synth.config import PoseVarietyConfig
from synth.motion.motion_file import FLOAT16_MAX_MM, MotionFileError, float16_joint_error, read_motion_set
from synth.motion.motion_file_source import MotionFileSource
from tools.build_motion_set import held_out_split, resample_rows


@pytest.fixture(scope="module")
def open_model():
    return BodyModel.load("open")


def test_round_trip(tmp_path):
    for dtype in ("float16", "float32"):
        path, clips = write_procedural_set(tmp_path / f"set_{dtype}.npz", pose_dtype=dtype, num=7)
        z = npz_arrays(path)
        assert all(v.dtype != object for v in z.values())  # nothing that needs pickle
        ms = read_motion_set(path)
        assert ms.names == [c.name for c in clips] and ms.split == [c.split for c in clips]
        assert ms.source == [c.source for c in clips]
        np.testing.assert_array_equal(ms.num_frames, [len(c.pose) for c in clips])
        np.testing.assert_array_equal(ms.fps, 30.0)
        np.testing.assert_array_equal(ms.source_fps, 120.0)
        assert ms.pose.dtype == dtype and ms.trans.dtype == np.float32
        assert ms.metadata == {"name": "procedural-test", "licence": "CC0", "acknowledgement": "none"}
        for c, clip in enumerate(clips):
            pose, trans = ms.clip(c)
            np.testing.assert_array_equal(pose, clip.pose.astype(dtype).astype(np.float32))
            np.testing.assert_array_equal(trans, clip.trans)
            np.testing.assert_array_equal(ms.source_frame[ms.offsets[c]:ms.offsets[c + 1]], clip.source_frame)
            some = np.array([len(clip.pose) - 1, 0, 2])
            np.testing.assert_array_equal(ms.clip(c, some)[0], pose[some])


def test_float16_error_bound(open_model):
    """float16 axis-angle moves the open model's joints by well under a pixel; the measure is of rounding only."""
    from synth.motion.procedural import ProceduralSource
    src = ProceduralSource(3, 40, fps=30.0, perturbation_deg=30.0)  # wide poses, headings over the full circle
    pose = np.concatenate([m.pose for m in src.load_many([(i, np.arange(s.num_frames))
                                                          for i, s in enumerate(src.sequences())])])
    assert np.abs(pose).max() > 3.0
    err = float16_joint_error(pose, open_model)
    assert err["max_mm"] < FLOAT16_MAX_MM and err["mean_mm"] < 0.2 and err["p99_mm"] < 1.0
    assert err["mean_mm"] > 0.0
    exact = float16_joint_error(pose.astype(np.float16).astype(np.float32), open_model)
    assert exact["max_mm"] == 0.0  # float16-representable poses round to themselves


def _rewrite(path, out, **change):
    z = npz_arrays(path)
    for k, v in change.items():
        if v is None:
            del z[k]
        else:
            z[k] = v(z) if callable(v) else v
    np.savez(out, **z)
    return str(out)


def _nan_at(key, row):
    def f(z):
        a = z[key].copy()
        a[row, 1] = np.nan
        return a
    return f


BAD = {  # case -> (change, key named, text in the message)
    "missing_key": (dict(clip_fps=None), "clip_fps", "missing"),
    "pose_shape": (dict(pose=lambda z: z["pose"][:, :69]), "pose", "(F, 72)"),
    "trans_shape": (dict(trans=lambda z: z["trans"][:-1]), "trans", "found shape"),
    "zero_frames": (dict(clip_offsets=lambda z: np.concatenate([[0, 0], z["clip_offsets"][2:]])), "clip_offsets",
                    "0 frames in clip '01/01_01'"),
    "fps_zero": (dict(clip_fps=lambda z: np.where(np.arange(len(z["clip_fps"])) == 1, 0.0, z["clip_fps"])),
                 "clip_fps", "0.0 for clip '02/02_01'"),
    "nan_pose": (dict(pose=_nan_at("pose", 40)), "pose", "NaN or inf in clip"),
    "nan_trans": (dict(trans=_nan_at("trans", 3)), "trans", "at frame 3"),
    "bad_split": (dict(clip_split=lambda z: np.where(z["clip_split"] == "val", "held-out", z["clip_split"])),
                  "clip_split", "'held-out'"),
    "duplicate_names": (dict(clip_names=lambda z: np.where(z["clip_names"] == "02/02_01", "01/01_01",
                                                             z["clip_names"])), "clip_names", "2 times"),
    "offsets_end": (dict(clip_offsets=lambda z: z["clip_offsets"] + np.r_[0, np.ones(len(z["clip_offsets"]) - 1,
                                                                                     np.int64)]),
                    "clip_offsets", "last"),
    "format": (dict(format=np.array("something-else")), "format", "'something-else'"),
    "pickled": (dict(metadata=np.array([{"a": 1}], dtype=object)), "metadata", "pickle"),
    "metadata_json": (dict(metadata=np.array("{not json")), "metadata", "JSON"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_files_name_the_file_and_key(tmp_path, case):
    good, _ = write_procedural_set(tmp_path / "good.npz", num=5)
    change, key, text = BAD[case]
    bad = _rewrite(good, tmp_path / f"{case}.npz", **change)
    with pytest.raises(MotionFileError) as e:
        read_motion_set(bad)
    msg = str(e.value)
    assert msg.startswith(bad + ": ") and f"'{key}'" in msg and text in msg, msg


def test_not_a_motion_file(tmp_path):
    p = tmp_path / "x.npz"
    p.write_bytes(b"PK\x03\x04 not a zip" * 4)
    with pytest.raises(MotionFileError, match=re.escape(str(p)) + ": not a readable"):
        read_motion_set(p)
    with pytest.raises(MotionFileError, match="no such motion file"):
        read_motion_set(tmp_path / "missing.npz")


def test_split_selection_is_clip_level_and_disjoint(tmp_path):
    path, clips = write_procedural_set(tmp_path / "s.npz", num=12)
    v = PoseVarietyConfig(mirror=True, perturbed_copies=2, random_poses=150)
    parts = {s: [q.name for q in MotionFileSource(path, s, v).sequences()] for s in ("train", "val", None)}
    assert set(parts["train"]).isdisjoint(parts["val"])
    assert set(parts["train"]) | set(parts["val"]) == set(parts[None])
    val = {c.name for c in clips if c.split == "val"}
    assert {n.split("~")[0] for n in parts["val"]} == val                  # copies follow their clip
    assert not any(n.split("~")[0] in val for n in parts["train"])
    assert sum(n.startswith("random-pose/") for n in parts["train"]) == 2  # 100 + 50 frames, train only
    src = MotionFileSource(path, "val")
    ms = read_motion_set(path)
    for i, s in enumerate(src.sequences()):  # every frame of a selected clip, unchanged
        c = ms.names.index(s.name)
        np.testing.assert_array_equal(src.load(i, np.arange(s.num_frames)).pose, ms.clip(c)[0])
    with pytest.raises(MotionFileError, match="'clip_split': expected clips of split 'test'"):
        MotionFileSource(path, "test")


def test_resample_by_time():
    fi = np.arange(1, 242)                        # a 120 fps take without its frame 0
    rows = resample_rows(fi, 120.0, 30.0)
    np.testing.assert_array_equal(fi[rows], np.arange(1, 242, 4))
    rows = resample_rows(np.arange(100), 100.0, 30.0)   # 3.33 native frames per sample: nearest
    np.testing.assert_array_equal(rows, np.floor(np.arange(30) * 10 / 3 + 0.5).astype(int))
    np.testing.assert_array_equal(resample_rows(np.arange(50), 24.0, 30.0), np.arange(50))  # slower: all
    gap = np.r_[0:10, 14:30]                      # frames 10-13 missing: the nearest present one
    np.testing.assert_array_equal(gap[resample_rows(gap, 120.0, 30.0)], [0, 4, 8, 14, 16, 20, 24, 28])


def test_held_out_rule():
    names = [f"{s:02d}/{s:02d}_{i:02d}" for s in (1, 2, 3) for i in range(1, 13)][:-5] + ["top"]
    split = held_out_split(names, every=8, offset=3)
    val = [n for n, s in zip(names, split) if s == "val"]
    assert val == ["01/01_04", "01/01_12", "02/02_04", "02/02_12", "03/03_04"]  # not "top" (its own folder)
    split = held_out_split(names, every=8, offset=3, test_folders=("02",))
    assert [n for n, s in zip(names, split) if s == "test"] == [n for n in names if n.startswith("02/")]
    assert [n for n, s in zip(names, split) if s == "val"] == ["01/01_04", "01/01_12", "03/03_04"]


# ---- the shipped CMU set -----------------------------------------------------------

def test_shipped_cmu_set():
    ms = read_motion_set(CMU_FILE)
    meta = ms.metadata
    assert len(ms.names) == 98 and ms.pose.dtype == np.float16 and meta["pose_dtype"] == "float16"
    np.testing.assert_array_equal(ms.fps, 30.0)
    np.testing.assert_allclose(ms.source_fps, 120.0, rtol=1e-5)   # Frame Time 0.0083333
    assert meta["float16_error_mm"]["max_mm"] <= FLOAT16_MAX_MM
    assert ACKNOWLEDGEMENT in meta["acknowledgement"] and "resell" in meta["licence"]
    with open(os.path.join(os.path.dirname(CMU_FILE), "LICENSE-CMU.txt")) as f:
        assert ACKNOWLEDGEMENT in f.read()
    # held-out subjects (test) and held-out clips of the others (val): the recorded rule applied to the names
    rule = meta["split_rule"]
    assert ms.split == held_out_split(ms.names, rule["every"], rule["offset"], rule["test_folders"])
    val = [n for n, s in zip(ms.names, ms.split) if s == "val"]
    test = [n for n, s in zip(ms.names, ms.split) if s == "test"]
    assert val == rule["val"] and test == rule["test"] and 0.10 <= len(val) / len(ms.names) <= 0.15
    assert {n.split("/")[0] for n in test} == set(rule["test_folders"]) == {"02", "08"}
    assert len({n.split("/")[0] for n in val}) == 6     # every other subject has held-out clips
    train = [n for n, s in zip(ms.names, ms.split) if s == "train"]
    assert set(val).isdisjoint(train) and {n.split("/")[0] for n in test}.isdisjoint(n.split("/")[0] for n in train)
    # whole clips at 30 fps: consecutive stored frames are 4 source frames apart, never frame 0 (T-pose)
    for c in range(len(ms.names)):
        sf = ms.source_frame[ms.offsets[c]:ms.offsets[c + 1]]
        assert sf[0] >= 1 and (np.diff(sf) == 4).all(), ms.names[c]
    assert json.dumps(meta)  # plain JSON


# ---- the builder, on a real CMU clip ------------------------------------------------

CMU_CLIP = os.path.join(os.path.dirname(__file__), "data", "cmu_02_01_walk.bvh")


def _bvh_tree(root):
    text = open(CMU_CLIP).read()
    for rel in ("02/02_01.bvh", "02/02_02.bvh", "03/03_01.bvh"):
        os.makedirs(root / rel.split("/")[0], exist_ok=True)
        (root / rel).write_text(text)
    os.makedirs(root / "05")
    (root / "05/05_01.bvh").write_text(text[:len(text) // 2])   # truncated in the middle of the frames
    (root / "notes.txt").write_text("not a take")


def test_build_motion_set_from_bvh(tmp_path):
    import subprocess
    import sys

    from synth_helpers import REPO

    from synth.motion.bvh import load_bvh_smpl
    root = tmp_path / "bvh"
    _bvh_tree(root)
    (tmp_path / "LICENCE.txt").write_text("free to use, not to resell")
    out = str(tmp_path / "set.npz")
    cmd = [sys.executable, "-m", "tools.build_motion_set", str(root), "--out", out, "--val-every", 2,
           "--val-offset", 1, "--licence", tmp_path / "LICENCE.txt", "--acknowledgement", "thanks"]
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONPATH=REPO)
    r = subprocess.run(list(map(str, cmd)), cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "05/05_01.bvh" in r.stderr  # the bad file is reported
    ms = read_motion_set(out)
    assert ms.names == ["02/02_01", "02/02_02", "03/03_01"] and ms.split == ["train", "val", "train"]
    ref = load_bvh_smpl(CMU_CLIP)
    assert ref.frame_index[0] == 1 and len(ref.pose) == 240        # the T-pose frame is not motion
    rows = np.arange(0, 240, 4)                                      # 120 -> 30 fps: every 4th frame
    for c in range(3):
        pose, trans = ms.clip(c)
        np.testing.assert_array_equal(pose, ref.pose[rows].astype(np.float16).astype(np.float32))
        np.testing.assert_array_equal(trans, ref.trans[rows])
        np.testing.assert_array_equal(ms.source_frame[ms.offsets[c]:ms.offsets[c + 1]], ref.frame_index[rows])
    np.testing.assert_array_equal(ms.fps, 30.0)
    meta = ms.metadata
    assert meta["licence"] == "free to use, not to resell" and meta["acknowledgement"] == "thanks"
    assert [s["path"] for s in meta["skipped"]] == ["05/05_01.bvh"] and meta["skipped"][0]["reason"]
    import hashlib
    assert meta["source"]["sha256"]["02/02_01.bvh"] == hashlib.sha256(open(CMU_CLIP, "rb").read()).hexdigest()
    assert meta["built"]["command"].startswith("python -m tools.build_motion_set BVH_DIR --out ")
    assert str(root) not in json.dumps(meta)                          # no local paths in a shipped file
    assert meta["split_rule"]["val"] == ["02/02_02"] and meta["pose_dtype"] == "float16"
    r = subprocess.run(list(map(str, cmd + ["--strict"])), cwd=REPO, env=env, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode != 0 and "05/05_01.bvh" in r.stderr and "Traceback" not in r.stderr
