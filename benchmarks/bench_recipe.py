"""What the training recipe buys: the keypoint branch trained for the same number of samples on
training sets that differ in one choice each (detector-like 2D errors, pose variety, body shapes,
rotations, the motion mix, the noise rates), evaluated on the standard held-out sets
(``tools/heldout_sets.py``: held-out CMU subjects and procedural primitives, each clean and with
detector-like 2D errors; last checkpoints).

    python benchmarks/bench_recipe.py --samples 200000          # prints a table, writes OUT/recipe.json
    python benchmarks/bench_recipe.py --only recipe,clean-2d     # some rows
    python benchmarks/bench_recipe.py --model lifter             # the MLP peer on the same rows

Equal samples are equal time for one network whatever the data, and robust to other load on the
machine. Every training set is made once under OUT/data (a rerun reuses it).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_lifting import _cli, format_table, train_run  # noqa: E402

from tools.generate_commands import POSE_VARIETY  # noqa: E402


def _rates(scale):
    return tuple(f"noise.detector.{kind}_scale={scale}" for kind in ("jitter", "miss", "swap"))


#: row -> (training sets: {name: (extra generate overrides, sampling weight)}, what the row changes)
ROWS = {
    "recipe": ({"cmu": ((), 1.0)}, "CMU training subjects, the paper's rotation / crop / jitter, detector-like 2D "
                                   "on half the samples"),
    "all-noisy": ({"cmu_noisy": (("noise.detector.clean_prob=0",), 1.0)}, "detector-like 2D on every sample"),
    "clean-2d": ({"cmu_clean": (("--no-detector-noise",), 1.0)}, "the same without detector-like 2D errors"),
    "noise-x0.5": ({"cmu_half": (_rates(0.5), 1.0)}, "jitter, miss and swap rates halved"),
    "noise-x2": ({"cmu_double": (_rates(2), 1.0)}, "jitter, miss and swap rates doubled"),
    "pose-variety": ({"cmu_variety": (POSE_VARIETY, 1.0)}, "+ mirrored clips, a perturbed copy, 2,000 random poses"),
    "mean-shape": ({"cmu_mean_shape": (("body.betas_std=0",), 1.0)}, "every body the mean shape"),
    "shapes-x1.5": ({"cmu_wide_shape": (("body.betas_std=1.5",), 1.0)}, "shapes drawn 1.5x wider"),
    "yaw-180": ({"cmu_yaw180": (("rotation.yaw_deg=[-180,180]",), 1.0)}, "yaw over the whole circle (paper: +-60)"),
    "mix-procedural": ({"cmu": ((), 0.7), "procedural": (None, 0.3)}, "+ 30% procedural primitives"),
    "samples-100k": ({"cmu_100k": (("num_samples=100000",), 1.0)}, "100,000 training samples (base 30,000)"),
}


def training_flags(folder, extra, samples):
    """``xformer generate`` argv of one training set: the demo's recipe (procedural motion where
    ``extra`` is None) with ``extra`` on top; ``--no-detector-noise`` leaves the 2D errors out."""
    from tools.generate_commands import training_command

    flags = [f for f in extra or () if f != "--no-detector-noise"]
    return training_command(folder, samples, "procedural" if extra is None else "cmu",
                            detector_noise="--no-detector-noise" not in (extra or ())) + flags


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--samples", type=int, default=200000, help="training samples of every run")
    p.add_argument("--train-samples", type=int, default=30000, help="size of each training set")
    p.add_argument("--val-samples", type=int, default=1000)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--model", default="keypoint", choices=("keypoint", "lifter"))
    p.add_argument("--only", default="", help="comma-separated rows (default: all)")
    p.add_argument("--out", default="bench_recipe_out")
    a = p.parse_args(argv)
    from tools import heldout_sets

    out = Path(a.out)
    data, log = out / "data", out / "log.txt"
    out.mkdir(parents=True, exist_ok=True)
    rows = {k: v for k, v in ROWS.items() if not a.only or k in a.only.split(",")}
    heldout = heldout_sets.generation_commands(data / "heldout", a.val_samples, workers=min(2, a.threads))
    for name, cmd in heldout.items():
        if not (data / "heldout" / name / "manifest.json").exists():
            _cli(cmd, a.threads, log)
    val = {n: data / "heldout" / n for n in heldout}
    label = "keypoint branch" if a.model == "keypoint" else "MLP lifter"
    results = []
    for row, (sets, what) in rows.items():
        specs = []
        for name, (extra, weight) in sets.items():
            if not (data / name / "manifest.json").exists():
                _cli(training_flags(data / name, extra, a.train_samples), a.threads, log)
            specs.append(f"{name}={data / name}:{weight}")
        r = train_run(label, specs, val, out, a.threads, log, samples=a.samples, run_name=f"{a.model}-{row}")
        r.update(model=row, changes=what)
        results.append(r)
        (out / "recipe.json").write_text(json.dumps({"network": label, "samples": a.samples, "rows": results},
                                                    indent=1, default=str))
    print(f"load average {os.getloadavg()[0]:.2f}; {label}, {a.samples:,d} training samples per row")
    for r in results:
        print(f"  {r['model']:16s} {r['changes']}")
    print(format_table(results, "training recipe -> held-out error (MPJPE / PA-MPJPE / PVE, mm)"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
