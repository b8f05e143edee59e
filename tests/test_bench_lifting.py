"""benchmarks/bench_lifting.py end to end at a tiny size: both networks, both budgets, one table."""
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_lifting_benchmark_trains_and_evaluates_both_networks(tmp_path):
    out = tmp_path / "bench"
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    r = subprocess.run([sys.executable, "benchmarks/bench_lifting.py", "--minutes", "0.02", "--samples", "512",
                        "--threads", "1", "--train-samples", "64", "--val-samples", "16", "--out", str(out)],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    rep = json.loads((out / "lifting.json").read_text())
    for budget in ("same_time", "same_samples"):
        rows = {row["model"]: row for row in rep[budget]}
        assert set(rows) == {"keypoint branch", "MLP lifter"}
        assert rows["MLP lifter"]["params"] == 4_335_688  # Martinez et al.: 1024 wide, 2 residual blocks
        for row in rows.values():
            assert list(row["eval"]) == ["subjects", "subjects_noisy", "procedural", "procedural_noisy"]
            for e in row["eval"].values():
                assert e["mpjpe"] > e["pa_mpjpe"] > 0 and row["samples"] > 0
                assert f"{e['mpjpe']:.1f}" in r.stdout
        assert rows["keypoint branch"]["eval"]["subjects_noisy"]["pve"] > 0
        assert rows["MLP lifter"]["eval"]["subjects_noisy"]["pve"] is None
    same = {row["model"]: row["samples"] for row in rep["same_samples"]}
    assert same["keypoint branch"] == 512 // 128 * 128 and same["MLP lifter"] == 512 // 256 * 256
    assert "same process CPU budget" in r.stdout and "same number of samples" in r.stdout
