"""Plots for reports: validation metrics against training time, loss terms against steps.

    python -m train.evaluation.report curves RUN [RUN ...] --out curves.png [--labels a b]
    python -m train.evaluation.report losses RUN --out losses.png [--terms kp/joints cons ...]

Reads the runs' ``val.csv`` / ``train.csv`` (written by the trainer).
"""
from __future__ import annotations

import argparse
import csv
from pathlib import Path
from typing import List, Optional, Sequence

from train.evaluation.figures import pyplot, save_figure

__all__ = ["read_csv", "plot_curves", "plot_losses"]


def read_csv(path) -> List[dict]:
    with open(path, newline="") as f:
        return [{k: _num(v) for k, v in row.items()} for row in csv.DictReader(f)]


def _num(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return v


def plot_curves(runs: Sequence[str], out, labels: Optional[Sequence[str]] = None,
                metrics=("mpjpe", "pa_mpjpe"), x: str = "time", rate: float = 0.0) -> Path:
    """Validation metrics (mm) against training wall time (``x="time"``, minutes) or samples seen.

    With ``x="samples"`` and ``rate`` (samples/s), a top axis converts samples to minutes at that rate.
    """
    plt = pyplot()
    fig, axes = plt.subplots(1, len(metrics), figsize=(5 * len(metrics), 3.8), squeeze=False)
    for i, run in enumerate(runs):
        rows = read_csv(Path(run) / "val.csv")
        t = [r["elapsed_s"] / 60 for r in rows] if x == "time" else [r["samples"] / 1000 for r in rows]
        for ax, m in zip(axes[0], metrics):
            ax.plot(t, [r[m] for r in rows], marker="o", ms=3, label=(labels[i] if labels else Path(run).name))
    for ax, m in zip(axes[0], metrics):
        ax.set_xlabel("training time (min, CPU wall clock)" if x == "time" else "training samples seen (thousands)")
        if x == "samples" and rate > 0:
            to_min, to_samples = (lambda k: k * 1000 / rate / 60), (lambda mn: mn * rate * 60 / 1000)
            top = ax.secondary_xaxis("top", functions=(to_min, to_samples))
            top.set_xlabel(f"minutes at {rate:g} samples/s (one CPU thread)", fontsize=8)
        ax.set_ylabel(f"{m.upper().replace('_', '-')} (mm)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, out)


def plot_losses(run: str, out, terms: Optional[Sequence[str]] = None) -> Path:
    """Every loss term of ``train.csv`` against the step (log scale), normalised to its first value."""
    plt = pyplot()
    rows = read_csv(Path(run) / "train.csv")
    skip = {"step", "samples", "lr", "samples_per_s", "elapsed_s", "grad_norm"}
    keys = list(terms) if terms else [k for k in rows[0] if k not in skip and any(r.get(k) for r in rows)]
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    steps = [r["step"] for r in rows]
    colors = plt.cm.tab20.colors
    for i, k in enumerate(keys):
        vals = [r.get(k) for r in rows]
        if not any(isinstance(v, float) and v > 0 for v in vals):
            continue
        style = dict(color=colors[(2 * i) % 20 if i < 10 else (2 * i + 1) % 20], ls="-" if i % 2 == 0 else "--", lw=1.2)
        axes[0].plot(steps, vals, label=k, **style)
        first = next(v for v in vals if isinstance(v, float) and v > 0)
        axes[1].plot(steps, [v / first for v in vals], label=k, **style)
    axes[0].set_title("loss terms")
    axes[1].set_title("relative to the first logged value")
    for ax in axes:
        ax.set_yscale("log")
        ax.set_xlabel("step")
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    return save_figure(fig, out)


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m train.evaluation.report")
    sub = p.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("curves")
    c.add_argument("runs", nargs="+")
    c.add_argument("--out", required=True)
    c.add_argument("--labels", nargs="+")
    c.add_argument("--x", choices=["time", "samples"], default="time")
    c.add_argument("--rate", type=float, default=0.0, help="samples/s for a minutes axis with --x samples")
    c = sub.add_parser("losses")
    c.add_argument("run")
    c.add_argument("--out", required=True)
    c.add_argument("--terms", nargs="+")
    a = p.parse_args(argv)
    if a.cmd == "curves":
        print(plot_curves(a.runs, a.out, a.labels, x=a.x, rate=a.rate))
    else:
        print(plot_losses(a.run, a.out, a.terms))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
