"""The standard held-out sets (tools/heldout_sets.py) through `xformer eval --heldout DIR`: generated on
first use, reused after, each noisy copy holding its clean set's samples with other input keypoints."""
import json
import os

import numpy as np
from synth_helpers import cli

from synth.motion.motion_file import read_motion_set
from synth.shards.reader import ShardDataset
from tools import heldout_sets


def test_eval_heldout_generates_the_sets_once_and_reports_each(tmp_path):
    root, out = tmp_path / "heldout", tmp_path / "eval.json"
    args = ("eval", "default", "--heldout", root, "--heldout-samples", 12, "--json", out)
    r = cli(*args, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    first = json.loads(out.read_text())
    names = heldout_sets.set_names()
    assert list(first["sources"]) == names and first["branches"]["kp"]["count"] == 12 * len(names)
    stamps = {n: os.stat(root / n / "manifest.json").st_mtime_ns for n in names}
    r = cli(*args, timeout=600)  # the second run reads the sets it finds
    assert r.returncode == 0, r.stderr[-2000:]
    assert stamps == {n: os.stat(root / n / "manifest.json").st_mtime_ns for n in names}
    assert json.loads(out.read_text())["sources"] == first["sources"]
    # held-out subjects come from the motion set's test clips only
    ms = read_motion_set(os.path.join(os.path.dirname(heldout_sets.__file__), "..", "synth", "data", "cmu_mb.npz"))
    test = {n for n, s in zip(ms.names, ms.split) if s == "test"}
    clean, noisy = ShardDataset(root / "subjects"), ShardDataset(root / "subjects_noisy")
    assert {clean[i]["source"] for i in range(12)} <= test
    for i in range(12):  # same samples, only the input keypoints differ
        for key in ("keypoints_2d_target", "joints_3d", "camera", "pose"):
            np.testing.assert_array_equal(clean[i][key], noisy[i][key])
    assert sum(not np.array_equal(clean[i]["keypoints_2d"], noisy[i]["keypoints_2d"]) for i in range(12)) >= 6
    # a noisy set is worse for the shipped network than its clean copy
    s = first["sources"]
    assert s["subjects_noisy"]["kp"]["mpjpe"] > s["subjects"]["kp"]["mpjpe"]
