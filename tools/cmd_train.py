"""`xformer train --config cfg.yaml [key.sub=value ...]`: train XFormer (or its keypoint branch).

Examples::

    xformer train --config train/configs/keypoint_mocap.yaml --data mocap=shards/train \\
        --val mocap=shards/val train.out_dir=runs/kp train.max_minutes=30
    xformer train --config train/configs/small_mixed.yaml --data mocap=shards/:0.5 images=img/:0.5
    xformer train --config runs/kp/config.yaml --resume auto            # continue where it stopped
    torchrun --nproc_per_node 4 -m tools.cli train --config ...            # DDP, same command

Exit codes: 0 done (max_steps or the time limit), 2 bad input (config, data files,
checkpoint; also a data file that broke during the run, after a checkpoint), 143 / 130 /
138 stopped by SIGTERM / SIGINT / SIGUSR1 with a checkpoint at that step.
"""
import sys
from pathlib import Path

from synth.shards.check import SHA256_MODES

CONFIG_DIR = Path(__file__).resolve().parent.parent / "train" / "configs"


def add_arguments(p):
    p.add_argument("--config", help="YAML config (a file, or the name of a ready one: "
                   "keypoint_mocap, small_mixed, large_mixed)")
    p.add_argument("--data", nargs="+", metavar="NAME=PATH[:WEIGHT]", default=None,
                   help="training sources (replace the config's): mocap=DIR:0.5 images=DIR:0.5 coco=DIR:0.2")
    p.add_argument("--val", nargs="+", metavar="NAME=PATH", default=None,
                   help="validation sources (the best checkpoint is chosen on these, never on test data)")
    p.add_argument("--image-root", metavar="DIR",
                   help="images of the .npz sources (the field's preprocessed files): their imgname paths start here")
    p.add_argument("--resume", nargs="?", const="auto", default=None, metavar="CHECKPOINT|auto",
                   help="continue from a checkpoint; 'auto' (the default without a value): the newest complete "
                        "checkpoint of train.out_dir, or a new run when there is none")
    p.add_argument("--skip-bad", action="store_true",
                   help="drop data files that fail the start-up check (listed, with the samples removed) "
                        "instead of stopping")
    p.add_argument("--sha256", choices=SHA256_MODES, default="auto",
                   help="hash shards against the manifest at start-up: auto (when the data is at most 1 GiB), "
                        "always, never (size and HDF5 checks always run)")
    p.add_argument("--trust-checkpoint", action="store_true",
                   help="load --resume / init checkpoints with full unpickling (only for files you wrote "
                        "yourself, e.g. with an older version: a pickle can run code)")
    p.add_argument("--print-config", action="store_true", help="print the resolved config and exit")
    p.add_argument("overrides", nargs="*", metavar="key.sub=value", help="config overrides")


def resolve_config_path(name):
    if not name:
        return None
    p = Path(name)
    if p.exists():
        return str(p)
    cand = CONFIG_DIR / (name if name.endswith(".yaml") else name + ".yaml")
    return str(cand) if cand.exists() else name


def split_overrides(args):
    """``--data a=X b=Y key.sub=v``: argparse puts the trailing overrides into the list; move them out.

    Source names never contain a dot, override keys always do.
    """
    overrides = list(args.overrides or [])
    lists = {}
    for name in ("data", "val"):
        keep = []
        for item in getattr(args, name) or []:
            (overrides if "." in item.split("=", 1)[0] else keep).append(item)
        lists[name] = keep if getattr(args, name) is not None else None
    return lists["data"], lists["val"], overrides


def run(args):
    from train.config import ConfigError, dump_config, load_config

    data, val, overrides = split_overrides(args)
    if args.resume and args.resume != "auto" and "=" in args.resume and not Path(args.resume).exists():
        overrides.append(args.resume)  # `--resume key=value`: argparse took an override for the path
        args.resume = "auto"
    if getattr(args, "quiet", False):
        overrides.append("train.progress=false")  # --quiet: the config's switch, set from the command line
    try:
        cfg = load_config(resolve_config_path(args.config), overrides, data, val)
    except ConfigError as e:
        print(f"xformer train: {e}", file=sys.stderr)
        return 2
    if args.image_root:
        for split in (cfg.data.train, cfg.data.val):
            for src in split.values():
                if src.path.endswith(".npz") and not src.image_root:
                    src.image_root = args.image_root
    if args.print_config:
        print(dump_config(cfg), end="")
        return 0
    from train.data.integrity import DataChecks, DataReadError
    from train.engine.checkpoint import CheckpointError
    from train.engine.launch import run_training

    try:
        result = run_training(cfg, resume=args.resume, checks=DataChecks(args.skip_bad, args.sha256),
                              trust_checkpoint=args.trust_checkpoint)
    except (ConfigError, CheckpointError, DataReadError) as e:
        print(f"xformer train: {e}", file=sys.stderr)
        return 2
    import os

    if int(os.environ.get("RANK", "0")) != 0:  # torchrun: rank 0 reports
        return int(result.get("exit_code", 0))
    best = result["best"]
    m = result["metrics"]
    trained = ""
    if result.get("clock") == "cpu":
        trained = f", {result['train_seconds'] / 60:.1f} CPU min of training"
    print(f"stopped at step {result['step']} ({result['stopped']}, {result['elapsed_s'] / 60:.1f} min{trained}, "
          f"{result['samples_seen']} samples)")
    if m:
        print("last validation: " + ", ".join(f"{k} {v:.1f}" for k, v in sorted(m.items()) if "/" not in k))
    if best.get("step", -1) >= 0:
        print(f"best {best['metric']} {best['value']:.1f} at step {best['step']}")
    files = [f for f in ("checkpoints/last.pt", "checkpoints/best.pt", "train.csv", "val.csv")
             if (Path(result["out_dir"]) / f).exists()]
    print(f"written to {result['out_dir']}/ ({', '.join(files)})")
    if result.get("exit_code"):
        print(f"stopped by {result['stopped']}: checkpoint {result['checkpoint']}; continue with --resume auto")
    return int(result.get("exit_code", 0))
