"""Build the shipped ``default`` checkpoint (``train/checkpoints/default.pt``) and its model-card facts.

    python tools/build_default_checkpoint.py --out build/default_ckpt --parallel   # 2 x 60 CPU-minutes
    python tools/build_default_checkpoint.py --out /tmp/x --minutes 0.05 --train-samples 256   # smoke run

Every step is an ``xformer`` command run in this process, so the card's ``commands`` are
exactly what ran:

1. training shards from the shipped CMU motion set's training subjects with pose variety
   (mirrored clips, one perturbed copy, random poses within joint limits), the paper's
   rotation / crop / jitter and the detector-like 2D errors; the standard held-out sets
   (``tools.heldout_sets``: held-out subjects, held-out procedural primitives and held-out clips,
   each clean and with detector-like 2D errors);
2. the keypoint branch (``keypoint_mocap``) and the MLP peer (``lifter_mocap``), each for the
   same process-CPU minutes on one thread (``train.clock=cpu``);
3. ``xformer eval`` of both last checkpoints on every held-out set;
4. the keypoint branch's weights-only file with the card facts (``python -m train.tasks.weights``).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RUNS = (("keypoint branch", "keypoint_mocap"), ("MLP lifter (peer)", "lifter_mocap"))


def _cli(argv, commands):
    """Run ``xformer ARGV`` here (exit on failure) and record it for the card."""
    from tools.cmd_demo import run_cli

    commands.append("xformer " + " ".join(argv))
    run_cli(argv, who="build_default_checkpoint")


def _cli_parallel(argvs, commands):
    """Run each ``xformer ARGV`` as its own process, all at once; exit if any fails."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    procs = [subprocess.Popen([sys.executable, "-m", "tools.cli", *argv], cwd=ROOT, env=env) for argv in argvs]
    codes = [p.wait() for p in procs]
    commands.extend("xformer " + " ".join(argv) for argv in argvs)
    for argv, rc in zip(argvs, codes):
        if rc:
            raise SystemExit(f"build_default_checkpoint: `xformer {' '.join(argv)}` failed with exit code {rc}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="work folder (data, runs, evaluations, card.json)")
    p.add_argument("--minutes", type=float, default=60.0, help="CPU minutes of training per network")
    p.add_argument("--train-samples", type=int, default=100000)
    p.add_argument("--val-samples", type=int, default=1000)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--parallel", action="store_true",
                   help="train the two networks at the same time, one process each (same CPU budget each)")
    p.add_argument("--weights", default=None, help="weights file to write (default: OUT/default.pt)")
    a = p.parse_args(argv)
    out = Path(a.out)
    data, commands = out / "data", []
    from tools import heldout_sets
    from tools.generate_commands import POSE_VARIETY, training_command

    t0 = time.time()
    _cli(training_command(data / "train", a.train_samples, "cmu", a.workers) + list(POSE_VARIETY), commands)
    val = heldout_sets.generation_commands(data / "heldout", a.val_samples, sets=tuple(heldout_sets.SETS),
                                           workers=a.workers)
    for argv in val.values():
        _cli(argv, commands)

    from tools.cmd_demo import trained_run

    trains = {config: ["train", "--config", config, "--data", f"cmu={data / 'train'}",
                       f"train.out_dir={out / 'runs' / config}", f"train.max_minutes={a.minutes}",
                       "train.max_steps=100000000", "schedule.horizon=time", "train.clock=cpu", "train.threads=1",
                       "train.val_every=0", "train.ckpt_every=500", "train.progress=false", "data.val={}"]
              for _, config in RUNS}
    if a.parallel:  # budgets are process CPU time: two processes on two cores do not shift them
        _cli_parallel(list(trains.values()), commands)
    results = {}
    for label, config in RUNS:
        run = out / "runs" / config
        if not a.parallel:
            _cli(trains[config], commands)
        ev = run / "eval.json"
        _cli(["eval", str(run / "checkpoints" / "last.pt"), *[f"{k}={data / 'heldout' / k}" for k in val],
              "--json", str(ev)], commands)
        sources = json.loads(ev.read_text())["sources"]
        results[label] = dict(trained_run(run), config=config, heldout={
            name: {k: s["kp"].get(k) for k in ("mpjpe", "pa_mpjpe", "pve")} for name, s in sources.items()})
        if all("body" in s for s in sources.values()):  # the body model fitted to the network's outputs
            results[label]["body_model"] = {name: s["body"] for name, s in sources.items()}

    dst = Path(a.weights) if a.weights else out / "default.pt"
    last = out / "runs" / "keypoint_mocap" / "checkpoints" / "last.pt"
    commands.append(f"python -m train.tasks.weights {last} {dst} --card {out / 'card.json'}")
    # the card ships inside the weights: the work folder is OUT there, not this machine's path
    commands = [c.replace(str(out), "OUT") for c in commands]
    card = {
        "network": "XFormer keypoint branch (keypoint_mocap), open body model, COCO-17 input",
        "data": {"motion": "shipped CMU motion set (synth/data/cmu_mb.npz), training subjects' clips, with pose "
                           "variety and detector-like 2D errors",
                 "training_samples": a.train_samples, "heldout": {k: heldout_sets.label(k) for k in val},
                 "licence": "CMU Graphics Lab Motion Capture Database (free to use and redistribute with "
                            "CMU's acknowledgement, synth/data/LICENSE-CMU.txt); open body model Apache-2.0 / CC0"},
        "budget": f"{a.minutes:g} process-CPU minutes per network, one thread",
        "results": results,
        "commands": commands,
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "built_in_s": round(time.time() - t0),
    }
    from synth.atomic_io import write_atomic
    write_atomic(out / "card.json", json.dumps(card, indent=1))
    from train.tasks.weights import export_weights

    export_weights(last, dst, card)
    print(json.dumps(results, indent=1))
    print(f"written {dst} ({dst.stat().st_size / 1e6:.2f} MB) and {out / 'card.json'}")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    sys.exit(main())
