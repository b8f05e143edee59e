"""`xformer eval [CHECKPOINT] DATA [DATA ...]`: MPJPE / PA-MPJPE / PVE (mm) of a checkpoint.

Prints the keypoint branch, the image branch (samples with images) and the
fused output, overall and per source (and per sequence with
``--per-sequence``); with ``--json PATH`` also writes everything as JSON there
(nothing is written otherwise).  DATA is a path (kind detected) or NAME=PATH; ``--heldout DIR``
adds the standard held-out sets (``tools/heldout_sets.py``), generated there on first use.
The field's ``.npz`` files are evaluated under ``--protocol`` (tools/eval_protocols.py).
"""
import json
import sys
from pathlib import Path

from tools.eval_protocols import add_protocol_arguments, run_protocols, wants_protocol


def add_arguments(p):
    p.add_argument("checkpoint", help="checkpoint file, run folder (uses checkpoints/best.pt, else last.pt) or "
                   "'default' (the shipped one, also used when only DATA is given)")
    p.add_argument("data", nargs="*", help="data to evaluate on: PATH or NAME=PATH (mocap/images/coco shards, "
                   "or the field's .npz files with --protocol)")
    p.add_argument("--heldout", metavar="DIR", default=None,
                   help="also evaluate the standard held-out sets (held-out CMU subjects and procedural primitives, "
                        "clean and with detector-like 2D errors), generated into DIR unless already there")
    p.add_argument("--heldout-samples", type=int, default=1000, help="samples of each standard held-out set")
    p.add_argument("--json", default=None, metavar="PATH", help="also write the results as JSON here")
    p.add_argument("--batch-size", type=int, default=128)
    p.add_argument("--workers", type=int, default=0)
    p.add_argument("--max-samples", type=int, default=0, help="first N samples of each source (0 = all)")
    p.add_argument("--clean-input", action="store_true",
                   help="feed the exact 2D keypoints (no jitter / dropout from the shards) as input")
    p.add_argument("--joints", choices=["all", "lsp14"], default="all",
                   help="joints to evaluate: all model joints, or the 14 LSP/H36M-like SMPL joints")
    p.add_argument("--decoded-keypoints", action="store_true",
                   help="samples with an image: feed the keypoints decoded from the predicted heatmaps to the "
                        "keypoint branch (inference from the image alone) instead of the data's 2D keypoints")
    p.add_argument("--per-sequence", action="store_true", help="also report every source sequence")
    p.add_argument("--device", default="cpu", help="cpu, cuda, cuda:N or mps (where this torch has them)")
    add_protocol_arguments(p)
    p.add_argument("--skip-bad", action="store_true",
                   help="drop data files that fail the start-up check (listed, with the samples removed)")
    p.add_argument("--sha256", choices=("auto", "always", "never"), default="auto",
                   help="hash shards against the manifest: auto (data up to 1 GiB), always, never")
    p.add_argument("--trust-checkpoint", action="store_true",
                   help="full unpickling of the checkpoint (only for files you wrote yourself: a pickle can run code)")


def _format(result):
    """The branches' table; ``body``: the body model fitted to the network's outputs (what predict
    writes), ``kp`` / ``img`` / ``fused``: the network's own joints and up-sampled mesh."""
    lines = []
    head = f"{'':28s}{'MPJPE':>9s}{'PA-MPJPE':>10s}{'PVE':>9s}{'turned%':>9s}{'edges%':>8s}{'n':>8s}"
    lines.append(head)

    def row(label, d, n=""):
        f = lambda k, w=9: f"{d[k]:{w}.1f}" if k in d else f"{'-':>{w}s}"  # noqa: E731
        lines.append(f"{label:28s}{f('mpjpe')}{f('pa_mpjpe', 10)}{f('pve')}{f('faces_turned')}"
                     f"{f('edges_stretched', 8)}{str(n):>8s}")

    for b, d in result["branches"].items():
        row(f"{b} (all)", d, d.get("count", ""))
    for s, per in result["sources"].items():
        for b, d in per.items():
            row(f"{b} [{s}]"[:28], d)
    lines.append("turned%: faces turned > 90 deg from the true surface; edges%: edges off by more than "
                 "x1.42 in length; body: the body model fitted to the network's joints and coarse mesh")
    return "\n".join(lines)


def _default_checkpoint(args):
    """`xformer eval DATA`: the shipped checkpoint."""
    from train.engine.checkpoint import CheckpointError, resolve_checkpoint

    if not args.data:
        args.checkpoint, args.data = "default", [args.checkpoint]
    if args.checkpoint != "default":
        return None
    try:
        args.checkpoint = str(resolve_checkpoint("default"))
    except CheckpointError as e:
        print(f"xformer eval: {e}", file=sys.stderr)
        return 2
    return None


def _add_heldout_sets(args):
    """Generate the standard held-out sets missing under ``args.heldout`` and append them to ``args.data``."""
    from tools import heldout_sets
    from tools.cmd_demo import run_cli

    root = Path(args.heldout)
    for name, argv in heldout_sets.generation_commands(root, args.heldout_samples).items():
        if not (root / name / "manifest.json").exists():
            run_cli(argv, who="xformer eval")
        args.data.append(f"{name}={root / name}")


def run(args):
    if args.heldout:  # `xformer eval CKPT --heldout DIR [DATA ...]`
        _add_heldout_sets(args)
    rc = _default_checkpoint(args)
    if rc is not None:
        return rc
    if wants_protocol(args):
        return run_protocols(args)
    import torch

    from train.config import ConfigError
    from train.data.build import build_source
    from train.data.config import DataConfig, SourceConfig
    from train.data.integrity import DataChecks, DataReadError, read_error_message
    from train.data.mixing import MixedDataset
    from train.engine.checkpoint import CheckpointError
    from train.engine.devices import DeviceError, resolve_device
    from train.engine.trainer import make_eval_loader
    from train.evaluation.evaluate import evaluate
    from train.model import H36M14_FROM_SMPL24
    from train.model.inference import fast_inference
    from train.tasks.weights import load_task

    try:
        device = resolve_device(args.device)
        loaded = load_task(args.checkpoint, trust=args.trust_checkpoint)
        task = loaded.task
        data = DataConfig()
        checks = DataChecks(args.skip_bad, args.sha256)
        names, sources = [], []
        for i, spec in enumerate(args.data):
            name, _, path = spec.rpartition("=") if "=" in spec else ("", "", spec)
            name = name or Path(path.rstrip("/")).name or f"data{i}"
            if not Path(path).exists():
                raise ConfigError(f"{path!r} does not exist")
            src = SourceConfig(path=path, kind=name if name in ("mocap", "images", "coco") else "auto",
                               max_samples=args.max_samples, clean_input=args.clean_input)
            names.append(name)
            sources.append(build_source(name, src, data, task, "val", checks))
        checks.finish()  # every bad file in one message (or dropped with --skip-bad)
    except (ConfigError, CheckpointError, DeviceError) as e:
        print(f"xformer eval: {e}", file=sys.stderr)
        return 2
    task.eval_decoded_input = bool(args.decoded_keypoints)
    task.to(device)
    dataset = MixedDataset(sources, names)
    loader = make_eval_loader(dataset, args.batch_size, args.workers)
    subset = H36M14_FROM_SMPL24 if args.joints == "lsp14" else None
    try:
        with torch.no_grad():  # scoped: the CLI also runs in-process (demo, tests)
            result = evaluate(task, fast_inference(task.model), loader, device, names, per_sequence=args.per_sequence,
                              joint_subset=subset, progress=not args.quiet)
    except DataReadError as e:  # a file that broke after the start-up check
        import gc

        gc.collect()  # the error's traceback holds the loader: stop its workers now, not at exit
        print(f"xformer eval: {read_error_message(e)}; nothing written", file=sys.stderr)
        return 2
    result["checkpoint"] = str(loaded.path)
    result["step"] = loaded.step
    result["data"] = list(args.data)
    result["clean_input"] = bool(args.clean_input)
    result["decoded_keypoints"] = bool(args.decoded_keypoints)
    result["joints"] = args.joints
    print(f"{loaded.path} (step {result['step']}), {len(dataset)} samples, mm")
    print(_format(result))
    if args.json:
        from synth.atomic_io import write_atomic

        write_atomic(args.json, json.dumps(result, indent=2) + "\n")
        print(f"written {args.json}")
    return 0
