"""`xformer demo` end to end at a tiny size: CMU shards, both networks, the comparison computed from their evals."""
import json
import os
import subprocess
import sys
from pathlib import Path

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
    for label, config in (("keypoint branch", "keypoint_mocap"), ("MLP lifter (peer)", "lifter_mocap")):
        ev = json.loads((out / "runs" / config / "eval_heldout.json").read_text())
        assert comp[label]["kp"] == ev["branches"]["kp"]  # the printed numbers are the evaluations'
        assert ev["branches"]["kp"]["count"] == 24
        assert comp[label]["samples"] > 0
    assert comp["keypoint branch"]["kp"]["pve"] is not None and comp["MLP lifter (peer)"]["kp"].get("pve") is None
    k, m = comp["keypoint branch"]["kp"], comp["MLP lifter (peer)"]["kp"]
    verdict = "ahead of" if k["mpjpe"] <= m["mpjpe"] and k["pa_mpjpe"] <= m["pa_mpjpe"] else "NOT ahead of"
    assert f"the keypoint branch is {verdict} the MLP lifter (peer)" in r.stdout
    assert f"{k['mpjpe']:.1f} vs {m['mpjpe']:.1f} mm" in r.stdout
    # shards come from the shipped CMU clips: training and held-out clips are disjoint
    from synth.shards import ShardDataset

    train = {ShardDataset(out / "data" / "train")[i]["source"] for i in range(0, 96, 7)}
    val = {ShardDataset(out / "data" / "val")[i]["source"] for i in range(24)}
    assert train and val and not train & val


def test_comparison_table_says_who_is_ahead():
    def res(mpjpe, pa):
        return {"params": 10, "samples": 5, "eval": {"branches": {"kp": {"mpjpe": mpjpe, "pa_mpjpe": pa}}}}

    lines = comparison_table({"a": res(50.0, 30.0), "b": res(60.0, 29.0)})
    assert "the a is NOT ahead of the b" in lines[-1]
    lines = comparison_table({"a": res(50.0, 30.0), "b": res(60.0, 31.0)})
    assert "the a is ahead of the b: MPJPE 50.0 vs 60.0 mm, PA-MPJPE 30.0 vs 31.0 mm" in lines[-1]
