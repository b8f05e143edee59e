"""`xformer demo` end to end at a tiny size: CMU shards, both networks, the comparison computed from their evals."""
import json
import os
import subprocess
import sys
from pathlib import Path

from tools import heldout_sets
from tools.cmd_demo import comparison_table

ROOT = Path(__file__).resolve().parent.parent


def test_demo_trains_both_networks_and_compares_their_evaluations(tmp_path):
    out = tmp_path / "demo"
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1", PYOPENGL_PLATFORM="egl")
    r = subprocess.run([sys.executable, "-m", "tools.cli", "demo", "--out", str(out), "--minutes", "0.05",
                        "--train-samples", "96", "--val-samples", "24", "--workers", "1"],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    comp = json.loads((out / "comparison.json").read_text())
    assert list(comp) == ["keypoint branch", "MLP lifter (peer)"]
    names = heldout_sets.set_names()
    assert names == ["subjects", "subjects_noisy", "procedural", "procedural_noisy"]
    for label, config in (("keypoint branch", "keypoint_mocap"), ("MLP lifter (peer)", "lifter_mocap")):
        ev = json.loads((out / "runs" / config / "eval_heldout.json").read_text())
        assert list(comp[label]["sets"]) == names
        for n in names:  # the printed numbers are the evaluations'
            assert comp[label]["sets"][n] == ev["sources"][n]["kp"]
        assert ev["branches"]["kp"]["count"] == 24 * len(names)
        assert comp[label]["samples"] > 0
    k, m = comp["keypoint branch"]["sets"], comp["MLP lifter (peer)"]["sets"]
    assert k["subjects"]["pve"] is not None and m["subjects"].get("pve") is None
    for n in names:
        ahead = k[n]["mpjpe"] <= m[n]["mpjpe"] and k[n]["pa_mpjpe"] <= m[n]["pa_mpjpe"]
        verdict = "ahead of" if ahead else "NOT ahead of"
        assert (f"the keypoint branch is {verdict} the MLP lifter (peer): MPJPE {k[n]['mpjpe']:.1f} vs "
                f"{m[n]['mpjpe']:.1f} mm") in r.stdout
        assert heldout_sets.label(n) in r.stdout
    # training subjects and held-out subjects are disjoint; a noisy copy holds the clean set's samples
    from synth.shards.reader import ShardDataset

    subject = lambda src: src.split("/")[0]  # noqa: E731
    train = {subject(ShardDataset(out / "data" / "train")[i]["source"]) for i in range(0, 96, 7)}
    clean, noisy = (ShardDataset(out / "data" / "heldout" / n) for n in ("subjects", "subjects_noisy"))
    assert train and not train & {subject(clean[i]["source"]) for i in range(24)}
    import numpy as np

    for i in range(24):
        a, b = clean[i], noisy[i]
        np.testing.assert_array_equal(a["keypoints_2d_target"], b["keypoints_2d_target"])
        np.testing.assert_array_equal(a["keypoints_2d"][:, :2], a["keypoints_2d_target"])
    assert any(not np.array_equal(clean[i]["keypoints_2d"], noisy[i]["keypoints_2d"]) for i in range(24))


def test_comparison_table_says_who_is_ahead():
    def res(mpjpe, pa):
        return {"params": 10, "samples": 5, "sets": {"subjects": {"mpjpe": mpjpe, "pa_mpjpe": pa},
                                                     "subjects_noisy": {"mpjpe": 2 * mpjpe, "pa_mpjpe": pa}}}

    lines = comparison_table({"a": res(50.0, 30.0), "b": res(60.0, 29.0)})
    assert "the a is NOT ahead of the b" in lines[-2] and "held-out subjects, clean 2D" in lines[-2]
    lines = comparison_table({"a": res(50.0, 30.0), "b": res(60.0, 31.0)})
    assert "the a is ahead of the b: MPJPE 100.0 vs 120.0 mm, PA-MPJPE 30.0 vs 31.0 mm" in lines[-1]
    assert "held-out subjects, detector-like 2D" in lines[-1]
