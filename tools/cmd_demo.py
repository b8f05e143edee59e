"""`xformer demo`: the main job end to end on built-in defaults, from nothing.

1. load the shipped open body model and print a summary;
2. generate a procedural MoCap training set and a held-out validation set
   (other seeds *and* other motion primitives);
3. render an inspect sheet of the training data (when `xformer inspect` and
   offscreen GL are available);
4. train the keypoint branch (``keypoint_mocap``) for a few minutes on CPU;
5. evaluate the best checkpoint on the held-out motions;
6. print where everything was written.

The defaults took 6.6 minutes on the 2-core development machine; ``--minutes`` and the
sample counts scale it.
"""
import sys
import time
from pathlib import Path

from smpl_layer import BodyModel, BodyModelError
from tools.cmd_info import summarise

TRAIN_PRIMITIVES = "walk,run,squat,reach,wave"
HELDOUT_PRIMITIVES = "sit,kick,turn"
#: keypoint_mocap steps per second at batch 32 on one core here: sizes the cosine schedule to the budget
#: (a slower machine stops at the time limit, a faster one earlier)
STEPS_PER_S = 2.0


def add_arguments(p):
    p.add_argument("--model", default="open", help="body model (default: the shipped open model)")
    p.add_argument("--out", default="demo_out", help="folder for everything the demo writes")
    p.add_argument("--minutes", type=float, default=8.0, help="training time budget (default 8)")
    p.add_argument("--train-samples", type=int, default=10000)
    p.add_argument("--val-samples", type=int, default=500)
    p.add_argument("--workers", type=int, default=2, help="generation worker processes")
    p.add_argument("--summary-only", action="store_true", help="only print the body model summary")


def _step(title):
    print(f"\n== {title}", flush=True)
    return time.time()


def _cli(argv):
    from tools.cli import main

    rc = main(argv)
    if rc:
        raise SystemExit(f"xformer demo: `xformer {' '.join(argv)}` failed with exit code {rc}")


def run(args):
    try:
        model = BodyModel.load(args.model)
    except BodyModelError as e:
        print(f"xformer demo: {e}")
        return 2
    print(summarise(model))
    if args.summary_only:
        return 0
    from tools.cli import SUBCOMMANDS

    out = Path(args.out)
    data, run_dir = out / "data", out / "runs" / "keypoint_mocap"
    t_all = time.time()
    written = {}

    t = _step(f"generate {args.train_samples} training samples ({TRAIN_PRIMITIVES}) and "
              f"{args.val_samples} held-out samples ({HELDOUT_PRIMITIVES}, other seeds)")
    gen = ["generate", "--model", args.model, "--workers", str(args.workers), "--quiet", "--samples-per-shard", "2048"]
    _cli(gen + ["--out", str(data / "train"), "--num-samples", str(args.train_samples), "--seed", "1",
                "--procedural-seed", "1", "--primitives", TRAIN_PRIMITIVES])
    _cli(gen + ["--out", str(data / "val"), "--num-samples", str(args.val_samples), "--seed", "2",
                "--procedural-seed", "2", "--primitives", HELDOUT_PRIMITIVES, "--shift-px", "0", "--scale", "1", "1"])
    written["training shards"] = data / "train"
    written["held-out shards"] = data / "val"
    print(f"   {time.time() - t:.0f} s")

    if "inspect" in SUBCOMMANDS:
        t = _step("inspect sheet of the training data")
        sheet = out / "inspect_train.png"
        try:
            _cli(["inspect", str(data / "train"), "--out", str(sheet), "--random", "6"])
            written["inspect sheet"] = sheet
        except SystemExit as e:  # no offscreen GL here: the demo goes on
            print(f"   skipped ({e})")
        print(f"   {time.time() - t:.0f} s")

    t = _step(f"train the keypoint branch on MoCap (keypoint_mocap) for {args.minutes:g} min on CPU")
    steps = max(50, int(args.minutes * 60 * STEPS_PER_S))
    _cli(["train", "--config", "keypoint_mocap", "--data", f"mocap={data / 'train'}", "--val",
          f"heldout={data / 'val'}", f"train.out_dir={run_dir}", f"train.max_minutes={args.minutes}",
          f"model.body_model={args.model}", f"train.max_steps={steps}", "train.val_every=200",
          "train.ckpt_every=200", "train.val_max_samples=300", "data.batch_size=32", "optim.lr=5e-4", "schedule.warmup_steps=100",
          "data.augment.shift_px=20", "data.augment.scale_min=0.9", "data.augment.scale_max=1.1"])
    print(f"   {time.time() - t:.0f} s")

    t = _step("evaluate the best checkpoint on the held-out motions (clean 2D input)")
    ev = run_dir / "eval_heldout.json"
    _cli(["eval", str(run_dir), f"heldout={data / 'val'}", "--json", str(ev), "--clean-input"])
    print(f"   {time.time() - t:.0f} s")

    written.update({
        "run folder": run_dir,
        "checkpoints": run_dir / "checkpoints",
        "training log (CSV)": run_dir / "train.csv",
        "validation log (CSV)": run_dir / "val.csv",
        "prediction plots": run_dir / "predictions_step*.png",
        "evaluation (JSON)": ev,
    })
    print(f"\n== done in {(time.time() - t_all) / 60:.1f} min; written:")
    for k, v in written.items():
        print(f"   {k:22s} {v}")
    sys.stdout.flush()
    return 0
