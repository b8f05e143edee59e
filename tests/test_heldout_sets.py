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


def _config(argv):
    from tools.cli import build_parser
    from tools.cmd_generate import build_config

    return build_config(build_parser().parse_args([str(a) for a in argv]))


def test_standard_sets_keep_their_dataset_identity(tmp_path):
    """The generate commands of the shipped checkpoint's data (tools.generate_commands) give the configs,
    hence the datasets, of their recorded hashes; a noisy copy differs from its set in noise.model only."""
    from tools.generate_commands import POSE_VARIETY, training_command

    card = {"train": training_command(tmp_path / "train", 100000, "cmu", 2) + list(POSE_VARIETY)}
    card.update(heldout_sets.generation_commands(tmp_path / "heldout", 1000, sets=tuple(heldout_sets.SETS)))
    want = {"train": "d9d3e7b18df064244e4b4ce423de8ec4f0d282e6c52359cfe9b662462348e8ea",
            "subjects": "7a5475da802dbf6514da7fe29b6bf3dd3f72fc117f9e36d6a1f64835db8fdf7e",
            "subjects_noisy": "a5ff6c9f84764ee3d71912bf11e1a27c4f7feb6837e4e8f26bca8c3eb62cea85",
            "procedural": "7117f7d5bfdfc2f3683c4a33d6d7878b9ee5688a8835b0572cfffc80c1760d2c",
            "clips": "8397a63aa60c126c8a3d515a0e34c32276bbb867343197b3551e8969bcd637ff"}
    configs = {name: _config(argv) for name, argv in card.items()}
    assert {n: configs[n].hash for n in want} == want
    t = configs["train"]
    assert (t.source.kind, t.source.split, t.seed, t.samples_per_shard) == ("cmu", "train", 1, 2048)
    assert (t.noise.model, t.noise.detector.clean_prob, t.source.pose_variety.random_poses) == ("detector", 0.5, 2000)
    for s in heldout_sets.SETS:
        clean, noisy = configs[s].to_dict(), configs[s + heldout_sets.NOISY_SUFFIX].to_dict()
        assert noisy.pop("noise") == {**clean.pop("noise"), "model": "detector"} and noisy == clean
        assert configs[s].jitter.shift_px == 0 and configs[s].jitter.scale == (1.0, 1.0)
