"""`xformer train --config cfg.yaml [key.sub=value ...]`: train XFormer (or its keypoint branch).

Examples::

    xformer train --config train/configs/keypoint_mocap.yaml --data mocap=shards/train \\
        --val mocap=shards/val train.out_dir=runs/kp train.max_minutes=30
    xformer train --config train/configs/small_mixed.yaml --data mocap=shards/:0.5 images=img/:0.5
    xformer train --config runs/kp/config.yaml --resume runs/kp          # continue where it stopped
    torchrun --nproc_per_node 4 -m tools.cli train --config ...            # DDP, same command
"""
import sys
from pathlib import Path

CONFIG_DIR = Path(__file__).resolve().parent.parent / "train" / "configs"


def add_arguments(p):
    p.add_argument("--config", help="YAML config (a file, or the name of a ready one: "
                   "keypoint_mocap, small_mixed, large_mixed)")
    p.add_argument("--data", nargs="+", metavar="NAME=PATH[:WEIGHT]", default=None,
                   help="training sources (replace the config's): mocap=DIR:0.5 images=DIR:0.5 coco=DIR:0.2")
    p.add_argument("--val", nargs="+", metavar="NAME=PATH", default=None,
                   help="validation sources (the best checkpoint is chosen on these, never on test data)")
    p.add_argument("--resume", nargs="?", const="__auto__", default=None, metavar="CHECKPOINT",
                   help="continue from a checkpoint (default: OUT_DIR/checkpoints/last.pt)")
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
    if args.resume and args.resume != "__auto__" and "=" in args.resume and not Path(args.resume).exists():
        overrides.append(args.resume)  # `--resume key=value`: argparse took an override for the path
        args.resume = "__auto__"
    try:
        cfg = load_config(resolve_config_path(args.config), overrides, data, val)
    except ConfigError as e:
        print(f"xformer train: {e}", file=sys.stderr)
        return 2
    if args.print_config:
        print(dump_config(cfg), end="")
        return 0
    resume = args.resume
    if resume == "__auto__":
        resume = str(Path(cfg.train.out_dir) / "checkpoints" / "last.pt")
    from train.checkpoint import CheckpointError
    from train.run import run_training

    try:
        result = run_training(cfg, resume=resume)
    except (ConfigError, CheckpointError) as e:
        print(f"xformer train: {e}", file=sys.stderr)
        return 2
    import os

    if int(os.environ.get("RANK", "0")) != 0:  # torchrun: rank 0 reports
        return 0
    best = result["best"]
    m = result["metrics"]
    print(f"stopped at step {result['step']} ({result['stopped']}, {result['elapsed_s'] / 60:.1f} min, "
          f"{result['samples_seen']} samples)")
    if m:
        print("last validation: " + ", ".join(f"{k} {v:.1f}" for k, v in sorted(m.items()) if "/" not in k))
    if best.get("step", -1) >= 0:
        print(f"best {best['metric']} {best['value']:.1f} at step {best['step']}")
    print(f"written to {result['out_dir']}/ (checkpoints/last.pt, checkpoints/best.pt, train.csv, val.csv)")
    return 0
