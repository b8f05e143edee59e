"""`xformer demo`: the main job end to end on built-in defaults, from nothing.

1. load the shipped open body model and print a summary;
2. generate a MoCap training set from the shipped CMU motions (training subjects' clips;
   ``--source procedural``: the procedural primitives walk / run / squat / reach / wave) with
   the detector-like 2D errors of the recipe, and the standard held-out sets
   (``tools.heldout_sets``: held-out CMU subjects and held-out procedural primitives, each
   clean and with detector-like errors);
3. render an inspect sheet of the training data (when offscreen GL is available);
4. train the keypoint branch (``keypoint_mocap``) for ``--minutes`` of CPU time (one thread,
   process CPU time: other jobs on the machine do not shift the budget between the two runs);
5. train the MLP lifter peer (``lifter_mocap``) on the same shards for the same time;
6. evaluate both last checkpoints on the held-out sets and print them side by side.
"""
import json
import sys
import time
from pathlib import Path

from smpl_layer import BodyModel, BodyModelError
from synth.atomic_io import write_atomic
from tools import heldout_sets
from tools.generate_commands import TRAIN_PRIMITIVES, training_command

#: label -> ready config; the keypoint branch first, its peer second
RUNS = (("keypoint branch", "keypoint_mocap"), ("MLP lifter (peer)", "lifter_mocap"))


def add_arguments(p):
    p.add_argument("--model", default="open", help="body model (default: the shipped open model)")
    p.add_argument("--out", default="demo_out", help="folder for everything the demo writes")
    p.add_argument("--source", choices=("cmu", "procedural"), default="cmu",
                   help="motion: the shipped CMU clips (default) or the procedural primitives")
    p.add_argument("--minutes", type=float, default=4.0,
                   help="CPU minutes of training of each of the two networks, one thread each (default 4)")
    p.add_argument("--train-samples", type=int, default=10000)
    p.add_argument("--val-samples", type=int, default=1000)
    p.add_argument("--workers", type=int, default=2, help="generation worker processes")
    p.add_argument("--no-peer", action="store_true", help="train the keypoint branch only")
    p.add_argument("--summary-only", action="store_true", help="only print the body model summary")


def _step(title):
    print(f"\n== {title}", flush=True)
    return time.time()


def run_cli(argv, who: str = "xformer demo", quiet: bool = False):
    """``xformer ARGV`` in this process (``quiet``: with ``--quiet``); a failure ends the caller (``who``) with
    its exit code named."""
    from tools.cli import main

    argv = list(argv) + (["--quiet"] if quiet and "--quiet" not in argv else [])
    rc = main(argv)
    if rc:
        raise SystemExit(f"{who}: `xformer {' '.join(argv)}` failed with exit code {rc}")


def _cell(kp):
    return f"{kp['mpjpe']:.1f} / {kp['pa_mpjpe']:.1f}"


def comparison_table(results):
    """{label: {"params", "samples", "sets": {name: kp metrics}}} -> the side-by-side lines the demo prints.

    One column per held-out set (MPJPE / PA-MPJPE, mm), then a verdict per set on the first two networks."""
    names = list(next(iter(results.values()))["sets"])
    lines = ["   MPJPE / PA-MPJPE (mm) of the last checkpoints on"]
    lines += [f"     [{i + 1}] {heldout_sets.label(n)}" for i, n in enumerate(names)]
    lines.append(f"   {'network':20s}{'params':>10s}{'samples':>10s}" + "".join(f"{f'[{i + 1}]':>14s}"
                                                                        for i in range(len(names))))
    for label, r in results.items():
        lines.append(f"   {label:20s}{r['params']:>10,d}{r['samples']:>10,d}"
                     + "".join(f"{_cell(r['sets'][n]):>14s}" for n in names))
        bodies = r.get("bodies", {})
        if any(bodies.get(n) for n in names):  # the body model fitted to the network's outputs
            lines.append(f"   {'  its body model, PVE':40s}" + "".join(
                f"{bodies[n]['pve']:>14.1f}" if bodies.get(n) else f"{'-':>14s}" for n in names))
    (a, ra), (b, rb) = list(results.items())[:2]
    for n in names:
        ka, kb = ra["sets"][n], rb["sets"][n]
        verdict = "ahead of" if ka["mpjpe"] <= kb["mpjpe"] and ka["pa_mpjpe"] <= kb["pa_mpjpe"] else "NOT ahead of"
        lines.append(f"   the {a} is {verdict} the {b}: MPJPE {ka['mpjpe']:.1f} vs {kb['mpjpe']:.1f} mm, "
                     f"PA-MPJPE {ka['pa_mpjpe']:.1f} vs {kb['pa_mpjpe']:.1f} mm ({heldout_sets.label(n)})")
    return lines


def trained_run(run_dir):
    """Parameters (without BatchNorm statistics), samples seen and training seconds of a run's last.pt."""
    from train.engine.checkpoint import load_checkpoint

    ck = load_checkpoint(Path(run_dir) / "checkpoints" / "last.pt", map_location="cpu")
    params = sum(v.numel() for k, v in ck["model"].items()
                 if not k.endswith(("running_mean", "running_var", "num_batches_tracked")))
    return {"params": params, "samples": int(ck["samples_seen"]), "train_s": float(ck.get("train_seconds", 0.0))}


def run(args):
    try:
        model = BodyModel.load(args.model)
    except BodyModelError as e:
        print(f"xformer demo: {e}")
        return 2
    from tools.cmd_info import summarise

    print(summarise(model))
    if args.summary_only:
        return 0
    from tools.cli import SUBCOMMANDS

    out = Path(args.out)
    data = out / "data"
    t_all = time.time()
    written = {}

    what = "the shipped CMU motions (training subjects)" if args.source == "cmu" else \
        f"procedural motion ({TRAIN_PRIMITIVES})"
    t = _step(f"generate {args.train_samples} training samples from {what} with detector-like 2D errors, and "
              f"{args.val_samples} of each held-out set, clean and with detector-like 2D errors")
    run_cli(training_command(data / "train", args.train_samples, args.source, args.workers, args.model))
    heldout = heldout_sets.generation_commands(data / "heldout", args.val_samples, workers=args.workers,
                                               model=args.model)
    for argv in heldout.values():
        run_cli(argv)
    written["training shards"] = data / "train"
    written["held-out shards"] = data / "heldout"
    print(f"   {time.time() - t:.0f} s")

    if "inspect" in SUBCOMMANDS:
        t = _step("inspect sheet of the training data")
        sheet = out / "inspect_train.png"
        try:
            run_cli(["inspect", str(data / "train"), "--out", str(sheet), "--random", "6"], quiet=args.quiet)
            written["inspect sheet"] = sheet
        except SystemExit as e:  # no offscreen GL here: the demo goes on
            print(f"   skipped ({e})")
        print(f"   {time.time() - t:.0f} s")

    results = {}
    for label, config in RUNS[:1] if args.no_peer else RUNS:
        run_dir = out / "runs" / config
        t = _step(f"train the {label} ({config}) on the same shards for {args.minutes:g} min on CPU")
        run_cli(["train", "--config", config, "--data", f"mocap={data / 'train'}", f"train.out_dir={run_dir}",
                 f"train.max_minutes={args.minutes}", "train.max_steps=100000000", "schedule.horizon=time",
                 "train.clock=cpu", "train.threads=1", f"model.body_model={args.model}", "train.val_every=0",
                 "train.ckpt_every=0", "data.val={}"], quiet=args.quiet)
        print(f"   {time.time() - t:.0f} s")
        ev = run_dir / "eval_heldout.json"
        run_cli(["eval", str(run_dir / "checkpoints" / "last.pt"),
                 *[f"{n}={data / 'heldout' / n}" for n in heldout], "--json", str(ev)], quiet=args.quiet)
        evaluation = json.loads(ev.read_text())
        results[label] = dict(trained_run(run_dir), eval=evaluation,
                              sets={n: evaluation["sources"][n]["kp"] for n in heldout},
                              bodies={n: evaluation["sources"][n].get("body") for n in heldout})
        written[f"{label} run"] = run_dir

    t = _step("held-out sets, last checkpoints")
    if len(results) > 1:
        print("\n".join(comparison_table(results)))
    write_atomic(out / "comparison.json", json.dumps(
        {k: {"params": v["params"], "samples": v["samples"], "sets": v["sets"], "bodies": v["bodies"]}
         for k, v in results.items()},
        indent=1))
    written["comparison (JSON)"] = out / "comparison.json"
    print(f"\n== done in {(time.time() - t_all) / 60:.1f} min; written:")
    for k, v in written.items():
        print(f"   {k:26s} {v}")
    sys.stdout.flush()
    return 0
