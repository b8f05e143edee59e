"""Lifting benchmark: the XFormer keypoint branch against the MLP lifter of Martinez et al.
(ICCV 2017), trained by the same trainer on the same shards, for the same time budget (process CPU time
by default, ``--clock wall`` for wall time) and, separately, for the same number of samples;
both evaluated on the same held-out shards.

    python benchmarks/bench_lifting.py                      # demo-sized data, made here (a few minutes)
    python benchmarks/bench_lifting.py --train DIR --val heldout=DIR --minutes 4 --samples 200000

Every run is a fresh ``xformer train`` process (``--threads`` intra-op threads, default 1, so
that a CPU-second is a second on an idle core; no periodic validation; the cosine spanning the
budget: ``schedule.horizon=time`` for the timed runs),
then ``xformer eval`` of its last checkpoint (never a checkpoint picked on the held-out set)
on the held-out sets as their shards hold them (the standard sets: clean and detector-like 2D).
Prints one table and writes ``OUT/lifting.json``.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: model label -> its ready config (train/configs)
MODELS = {"keypoint branch": "keypoint_mocap", "MLP lifter": "lifter_mocap"}


def _cli(args, threads, log):
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))
    with open(log, "a") as f:
        f.write("$ xformer " + " ".join(args) + "\n")
        f.flush()
        r = subprocess.run([sys.executable, "-m", "tools.cli"] + args, cwd=ROOT, env=env, stdout=f,
                           stderr=subprocess.STDOUT, text=True)
    if r.returncode:
        raise SystemExit(f"bench_lifting: `xformer {' '.join(args)}` failed ({r.returncode}); see {log}")


def make_data(out: Path, train_samples: int, val_samples: int, threads: int, log: Path, source: str):
    """The demo's recipe: training shards and the standard held-out sets, clean and noisy."""
    from tools import heldout_sets
    from tools.generate_commands import training_command

    _cli(training_command(out / "train", train_samples, source, min(2, threads)), threads, log)
    val = heldout_sets.generation_commands(out / "heldout", val_samples, workers=min(2, threads))
    for args in val.values():
        _cli(args, threads, log)
    return out / "train", {n: out / "heldout" / n for n in val}


def train_run(label, train_dir, val, out, threads, log, minutes=0.0, samples=0, extra=(), run_name=None,
              clock="cpu"):
    """One `xformer train` run; the budget is ``minutes`` of training (on ``clock``) or ``samples`` samples.

    ``train_dir``: a shard folder, or a list of ``NAME=DIR[:WEIGHT]`` training sources.
    """
    from tools.cmd_train import resolve_config_path
    from train.config import load_config

    cfg_name = MODELS[label]
    batch = load_config(resolve_config_path(cfg_name)).data.batch_size
    run_dir = out / ("time" if minutes else "samples") / (run_name or cfg_name)
    data = list(train_dir) if isinstance(train_dir, (list, tuple)) else [f"mocap={train_dir}"]
    # no validation during the run: the budget is training alone, and nothing is picked on held-out data
    args = ["train", "--config", cfg_name, "--data", *data, f"train.out_dir={run_dir}",
            "train.val_every=0", "train.ckpt_every=0", "train.num_visualize=0", "train.progress=false",
            "data.num_workers=0", "data.val={}"]
    if minutes:
        args += [f"train.max_minutes={minutes}", "train.max_steps=100000000", "schedule.horizon=time",
                 f"train.clock={clock}"]
    else:
        args += [f"train.max_steps={max(1, samples // batch)}"]
    t0 = time.time()
    _cli(args + [f"train.threads={threads}"] + list(extra), threads, log)
    wall = time.time() - t0
    from tools.cmd_demo import trained_run

    run = trained_run(run_dir)
    seen, secs = run["samples"], run["train_s"] or wall
    res = {"model": label, "config": cfg_name, "params": run["params"], "samples": seen, "train_s": secs,
           "samples_per_s": seen / max(secs, 1e-9), "process_s": wall}
    ev = run_dir / "eval.json"
    _cli(["eval", str(run_dir / "checkpoints" / "last.pt"), *[f"{k}={v}" for k, v in val.items()],
          "--json", str(ev)], threads, log)
    sources = json.loads(ev.read_text())["sources"]
    res["eval"] = {name: {k: d["kp"].get(k) for k in ("mpjpe", "pa_mpjpe", "pve")} for name, d in sources.items()}
    return res


def format_table(rows, title):
    names = list(dict.fromkeys(n for r in rows for n in r["eval"]))
    w = max(18, max(len(r["model"]) for r in rows) + 2)
    head = f"{'model':{w}s}{'params':>10s}{'samples/s':>11s}{'samples':>10s}{'train s':>9s}"
    for n in names:
        head += f"  {n + ' MPJPE / PA / PVE (mm)':>32s}"
    lines = [title, head]
    for r in rows:
        line = (f"{r['model']:{w}s}{r['params']:>10,d}{r['samples_per_s']:>11,.0f}{r['samples']:>10,d}"
                f"{r['train_s']:>9.0f}")
        for n in names:
            e = r["eval"].get(n, {})
            pve = f"{e['pve']:.1f}" if e.get("pve") is not None else "-"
            line += f"  {e.get('mpjpe', float('nan')):>14.1f} / {e.get('pa_mpjpe', float('nan')):5.1f} / {pve:>6s}"
        lines.append(line)
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--train", help="training shards (default: demo-sized data made under OUT/data)")
    p.add_argument("--val", nargs="*", default=[], metavar="NAME=DIR", help="held-out shards")
    p.add_argument("--minutes", type=float, default=2.0, help="training budget per model, same-time runs")
    p.add_argument("--clock", choices=("cpu", "wall"), default="cpu",
                   help="what --minutes counts: process CPU time (default: other jobs on the machine do not "
                        "shift it between the runs) or wall time")
    p.add_argument("--samples", type=int, default=100000, help="samples per model, same-sample runs (0: skip)")
    p.add_argument("--threads", type=int, default=1,
                   help="intra-op threads of every run (1: CPU time equals wall time on an idle core)")
    p.add_argument("--train-samples", type=int, default=10000, help="size of the data made here")
    p.add_argument("--val-samples", type=int, default=500)
    p.add_argument("--source", default="cmu", help="motion of the data made here: cmu (default) | procedural")
    p.add_argument("--out", default="bench_lifting_out")
    a = p.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    log = out / "log.txt"
    if a.train:
        train_dir = Path(a.train)
        val = dict(v.split("=", 1) if "=" in v else (Path(v).name, v) for v in a.val)
    else:
        train_dir, val = make_data(out / "data", a.train_samples, a.val_samples, a.threads, log, a.source)
    if not val:
        raise SystemExit("bench_lifting: give --val NAME=DIR (held-out shards)")
    load = os.getloadavg()
    report = {"threads": a.threads, "minutes": a.minutes, "clock": a.clock, "samples": a.samples,
              "loadavg_before": load,
              "train": str(train_dir), "val": {k: str(v) for k, v in val.items()}}
    tables = []
    if a.minutes > 0:
        rows = [train_run(label, train_dir, val, out, a.threads, log, minutes=a.minutes, clock=a.clock)
                for label in MODELS]
        report["same_time"] = rows
        what = "process CPU" if a.clock == "cpu" else "wall-clock"
        tables.append(format_table(rows, f"same {what} budget: {a.minutes:g} min of training each, "
                                         f"{a.threads} thread(s)"))
    if a.samples > 0:
        rows = [train_run(label, train_dir, val, out, a.threads, log, samples=a.samples) for label in MODELS]
        report["same_samples"] = rows
        tables.append(format_table(rows, f"same number of samples: {a.samples:,d} each"))
    report["loadavg_after"] = os.getloadavg()
    (out / "lifting.json").write_text(json.dumps(report, indent=1))
    print(f"load average before / after: {load[0]:.2f} / {report['loadavg_after'][0]:.2f} "
          f"({os.cpu_count()} cores); held-out input: clean 2D; metrics of last.pt")
    print("\n\n".join(tables))
    return 0


if __name__ == "__main__":
    sys.exit(main())
