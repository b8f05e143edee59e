"""`xformer demo`: the main job end to end on built-in defaults, from nothing.

1. load the shipped open body model and print a summary;
2. generate a MoCap training set from the shipped CMU motions (training clips) and a
   held-out set from other, whole clips (``--source procedural`` uses the procedural
   primitives instead: held-out sets then hold other primitives);
3. render an inspect sheet of the training data (when offscreen GL is available);
4. train the keypoint branch (``keypoint_mocap``) for ``--minutes`` of CPU time (one thread,
   process CPU time: other jobs on the machine do not shift the budget between the two runs);
5. train the MLP lifter peer (``lifter_mocap``) on the same shards for the same time;
6. evaluate both last checkpoints on the held-out motions and print them side by side.
"""
import json
import sys
import time
from pathlib import Path

from smpl_layer import BodyModel, BodyModelError

TRAIN_PRIMITIVES = "walk,run,squat,reach,wave"
HELDOUT_PRIMITIVES = "sit,kick,turn"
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


def source_arguments(source):
    """``xformer generate`` flags of the (training, held-out) sets of a demo source."""
    if source == "cmu":
        return ["--source", "cmu", "--split", "train"], ["--source", "cmu", "--split", "val"]
    return (["--primitives", TRAIN_PRIMITIVES, "--procedural-seed", "1"],
            ["--primitives", HELDOUT_PRIMITIVES, "--procedural-seed", "2"])


def generation_commands(data, train_samples, val_samples, workers=2, extra=None, model="open"):
    """The two ``xformer generate`` argument lists: training set (the paper's recipe) and held-out
    set (other motions, other seed, no crop jitter: framed like the training data's mean)."""
    train_src, val_src = extra if extra is not None else source_arguments("cmu")
    gen = ["generate", "--model", model, "--workers", str(workers), "--quiet", "--samples-per-shard", "2048"]
    data = Path(data)
    return [gen + ["--out", str(data / "train"), "--num-samples", str(train_samples), "--seed", "1"] + train_src,
            gen + ["--out", str(data / "val"), "--num-samples", str(val_samples), "--seed", "2",
                   "--shift-px", "0", "--scale", "1", "1"] + val_src]


def _step(title):
    print(f"\n== {title}", flush=True)
    return time.time()


def run_cli(argv, who: str = "xformer demo"):
    """``xformer ARGV`` in this process; a failure ends the caller (``who``) with its exit code named."""
    from tools.cli import main

    rc = main(argv)
    if rc:
        raise SystemExit(f"{who}: `xformer {' '.join(argv)}` failed with exit code {rc}")


def comparison_table(results):
    """{label: eval JSON} -> the side-by-side lines the demo prints (computed from the files)."""
    lines = [f"   {'network':20s}{'params':>10s}{'samples':>10s}{'MPJPE':>9s}{'PA-MPJPE':>10s}{'PVE':>8s}"
             f"{'body PVE':>10s}"]
    for label, r in results.items():
        kp = r["eval"]["branches"]["kp"]
        body = r["eval"]["branches"].get("body", {})  # the body model fitted to the network's outputs
        pve = f"{kp['pve']:8.1f}" if kp.get("pve") is not None else f"{'-':>8s}"
        body_pve = f"{body['pve']:10.1f}" if body.get("pve") is not None else f"{'-':>10s}"
        lines.append(f"   {label:20s}{r['params']:>10,d}{r['samples']:>10,d}{kp['mpjpe']:9.1f}"
                     f"{kp['pa_mpjpe']:10.1f}{pve}{body_pve}")
    (a, ra), (b, rb) = list(results.items())[:2]
    ka, kb = ra["eval"]["branches"]["kp"], rb["eval"]["branches"]["kp"]
    ahead = ka["mpjpe"] <= kb["mpjpe"] and ka["pa_mpjpe"] <= kb["pa_mpjpe"]
    verdict = "ahead of" if ahead else "NOT ahead of"
    lines.append(f"   the {a} is {verdict} the {b}: MPJPE {ka['mpjpe']:.1f} vs {kb['mpjpe']:.1f} mm, "
                 f"PA-MPJPE {ka['pa_mpjpe']:.1f} vs {kb['pa_mpjpe']:.1f} mm (held-out clips, clean 2D)")
    return lines


def trained_run(run_dir):
    """Parameters (without BatchNorm statistics), samples seen and training seconds of a run's last.pt."""
    from train.checkpoint import load_checkpoint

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

    what = "the shipped CMU motions (training clips / held-out clips)" if args.source == "cmu" else \
        f"procedural motion ({TRAIN_PRIMITIVES} / held-out {HELDOUT_PRIMITIVES})"
    t = _step(f"generate {args.train_samples} training and {args.val_samples} held-out samples from {what}")
    for argv in generation_commands(data, args.train_samples, args.val_samples, args.workers,
                                    source_arguments(args.source), args.model):
        run_cli(argv)
    written["training shards"] = data / "train"
    written["held-out shards"] = data / "val"
    print(f"   {time.time() - t:.0f} s")

    if "inspect" in SUBCOMMANDS:
        t = _step("inspect sheet of the training data")
        sheet = out / "inspect_train.png"
        try:
            run_cli(["inspect", str(data / "train"), "--out", str(sheet), "--random", "6"])
            written["inspect sheet"] = sheet
        except SystemExit as e:  # no offscreen GL here: the demo goes on
            print(f"   skipped ({e})")
        print(f"   {time.time() - t:.0f} s")

    results = {}
    for label, config in RUNS[:1] if args.no_peer else RUNS:
        run_dir = out / "runs" / config
        t = _step(f"train the {label} ({config}) on the same shards for {args.minutes:g} min on CPU")
        run_cli(["train", "--config", config, "--data", f"mocap={data / 'train'}", "--val", f"heldout={data / 'val'}",
              f"train.out_dir={run_dir}", f"train.max_minutes={args.minutes}", "train.max_steps=100000000",
              "schedule.horizon=time", "train.clock=cpu", "train.threads=1", f"model.body_model={args.model}",
              "train.val_every=0", "train.ckpt_every=0"])
        print(f"   {time.time() - t:.0f} s")
        ev = run_dir / "eval_heldout.json"
        run_cli(["eval", str(run_dir / "checkpoints" / "last.pt"), f"heldout={data / 'val'}", "--json", str(ev),
              "--clean-input"])
        results[label] = dict(trained_run(run_dir), eval=json.loads(ev.read_text()))
        written[f"{label} run"] = run_dir

    t = _step("held-out motions, last checkpoints, clean 2D input")
    if len(results) > 1:
        print("\n".join(comparison_table(results)))
    (out / "comparison.json").write_text(json.dumps(
        {k: {"params": v["params"], "samples": v["samples"], "kp": v["eval"]["branches"]["kp"]}
         for k, v in results.items()}, indent=1))
    written["comparison (JSON)"] = out / "comparison.json"
    print(f"\n== done in {(time.time() - t_all) / 60:.1f} min; written:")
    for k, v in written.items():
        print(f"   {k:26s} {v}")
    sys.stdout.flush()
    return 0
