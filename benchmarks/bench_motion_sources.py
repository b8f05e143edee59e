"""What the training motion buys: the keypoint branch trained for the same budget on procedural
motion, on the shipped CMU clips, on both, and on CMU with pose variety (mirrored clips,
perturbed copies, random poses), evaluated on held-out CMU clips and held-out procedural
primitives (clean 2D, last checkpoints).

    python benchmarks/bench_motion_sources.py --samples 40000      # prints a table, writes OUT/sources.json
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_lifting import _cli, format_table, train_run  # noqa: E402

VARIETY = ["--mirror", "--perturbed-copies", "1", "--random-poses", "2000"]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=0.0, help="training time of every run (0: use --samples)")
    p.add_argument("--samples", type=int, default=40000,
                   help="samples of every run (the same network costs the same per sample, whatever the motion: "
                        "equal samples is equal time, and robust to other load on the machine)")
    p.add_argument("--train-samples", type=int, default=10000)
    p.add_argument("--val-samples", type=int, default=500)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--model", default="keypoint", choices=("keypoint", "lifter"),
                   help="network to train: the keypoint branch (default) or the MLP lifter")
    p.add_argument("--out", default="bench_sources_out")
    a = p.parse_args(argv)
    out = Path(a.out)
    data = out / "data"
    log = out / "log.txt"
    out.mkdir(parents=True, exist_ok=True)
    from tools.cmd_demo import HELDOUT_PRIMITIVES, TRAIN_PRIMITIVES

    gen = ["generate", "--workers", str(min(2, a.threads)), "--quiet", "--samples-per-shard", "2048"]
    sets = {
        "procedural": ["--num-samples", str(a.train_samples), "--seed", "1", "--procedural-seed", "1",
                       "--primitives", TRAIN_PRIMITIVES],
        "cmu": ["--num-samples", str(a.train_samples), "--seed", "1", "--source", "cmu", "--split", "train"],
        "cmu_variety": ["--num-samples", str(a.train_samples), "--seed", "1", "--source", "cmu", "--split", "train",
                        *VARIETY],
        "val_cmu": ["--num-samples", str(a.val_samples), "--seed", "2", "--source", "cmu", "--split", "val",
                    "--shift-px", "0", "--scale", "1", "1"],
        "val_procedural": ["--num-samples", str(a.val_samples), "--seed", "2", "--procedural-seed", "2",
                           "--primitives", HELDOUT_PRIMITIVES, "--shift-px", "0", "--scale", "1", "1"],
    }
    for name, args in sets.items():
        if not (data / name / "manifest.json").exists():
            _cli(gen + ["--out", str(data / name)] + args, a.threads, log)
    val = {"heldout_cmu": data / "val_cmu", "heldout_procedural": data / "val_procedural"}
    runs = {
        "procedural only": [f"procedural={data / 'procedural'}"],
        "CMU only": [f"cmu={data / 'cmu'}"],
        "CMU + procedural (0.5 / 0.5)": [f"cmu={data / 'cmu'}:0.5", f"procedural={data / 'procedural'}:0.5"],
        "CMU + pose variety": [f"cmu={data / 'cmu_variety'}"],
    }
    label = "keypoint branch" if a.model == "keypoint" else "MLP lifter"
    rows = []
    for i, (name, specs) in enumerate(runs.items()):
        r = train_run(label, specs, val, out, a.threads, log, minutes=a.minutes, samples=a.samples,
                      run_name=f"run{i}")
        r["model"] = name
        rows.append(r)
    report = {"minutes": a.minutes, "samples": a.samples, "network": label, "loadavg": os.getloadavg(), "runs": rows}
    (out / "sources.json").write_text(json.dumps(report, indent=1, default=str))
    budget = f"{a.minutes:g} min" if a.minutes else f"{a.samples:,d} samples"
    print(f"load average {report['loadavg'][0]:.2f}; {label}, {budget} of training per run")
    print(format_table(rows, "training motion -> held-out error"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
