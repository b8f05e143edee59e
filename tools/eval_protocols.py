"""`xformer eval CHECKPOINT NAME=FILE.npz --protocol P`: the field's protocols on its npz files.

The part of ``xformer eval`` for the preprocessed dataset files of SPIN / PARE /
CLIFF (train/data/spin_npz.py) under a standard protocol (train/evaluation/protocols.py):
prints a table (overall and per action / sequence) and, with ``--json PATH``, writes the JSON.
"""
import json
import sys
from pathlib import Path

PROTOCOL_HELP = ("h36m-p1 (all cameras) | h36m-p2 (frontal camera) | 3dpw (+ PVE) | 3dhp (PCK@150mm, AUC) | "
                 "none (14 joints, every row); for the field's .npz files")


def add_protocol_arguments(p):
    from train.evaluation.protocols import H36M_FRONTAL_CAMERA, PROTOCOLS

    p.add_argument("--protocol", choices=PROTOCOLS, default=None, help=PROTOCOL_HELP)
    p.add_argument("--image-root", metavar="DIR", help=".npz data: the folder its imgname paths start from "
                   "(runs the image branch; with --decoded-keypoints the keypoint branch reads the heatmaps)")
    p.add_argument("--j-regressor", metavar="J_regressor_h36m.npy",
                   help="(17, V) Human3.6M regressor: evaluation joints from the predicted SMPL mesh, "
                        "as the field does")
    p.add_argument("--smpl-model", metavar="PATH",
                   help="licensed SMPL model file or folder (SMPL_MALE/FEMALE/NEUTRAL): the ground truth of files "
                        "without 'S' (3DPW) and PVE")
    p.add_argument("--joint-order", choices=("auto", "spin24", "h36m17", "3dhp17"), default="auto",
                   help=".npz data: the joint order of 'part' / 'S' (auto: SPIN's 24, or for 17 joints Human3.6M's "
                        "or MPI-INF-3DHP's, told by the bodies' geometry)")
    p.add_argument("--frontal-camera", default=H36M_FRONTAL_CAMERA,
                   help=f"h36m-p2: the camera id kept when a file holds several (default {H36M_FRONTAL_CAMERA})")


def wants_protocol(args) -> bool:
    """npz data or an explicit protocol: this module's path rather than the shard evaluation."""
    return args.protocol is not None or any(_split(s)[1].endswith(".npz") for s in args.data)


def _split(spec):
    name, _, path = spec.rpartition("=") if "=" in spec else ("", "", spec)
    return name or Path(path).stem, path


def _smpl_loader(path):
    from smpl_layer import BodyModel

    cache = {}
    gendered = Path(path).is_dir()

    def load(g):
        key = g if gendered else "any"
        if key not in cache:
            cache[key] = BodyModel.load(path, gender={"m": "male", "f": "female"}.get(g, "neutral")) \
                if gendered else BodyModel.load(path)
        return cache[key]
    return load


def _format(results):
    cols = [("mpjpe", "MPJPE"), ("pa_mpjpe", "PA-MPJPE"), ("pve", "PVE"), ("pck", "PCK"), ("auc", "AUC")]
    used = [(k, h) for k, h in cols if any(k in r["metrics"] for r in results)]
    lines = [f"{'':30s}" + "".join(f"{h:>10s}" for _, h in used) + f"{'n':>8s}"]

    def row(label, m):
        cells = "".join(f"{m[k]:10.1f}" if k in m else f"{'-':>10s}" for k, _ in used)
        lines.append(f"{label[:30]:30s}{cells}{m.get('count', ''):>8}")

    for r in results:
        row(f"{r['data']} ({r['protocol']})", r["metrics"])
        for g, m in r["groups"].items():
            row(f"  {g}", m)
        for note in r["notes"]:
            lines.append(f"  note: {note}")
    return "\n".join(lines)


def run_protocols(args) -> int:
    import numpy as np

    from train.config import ConfigError
    from train.data.spin_npz import SpinFileError, SpinNpzSource
    from train.engine.checkpoint import CheckpointError
    from train.engine.devices import DeviceError, resolve_device
    from train.evaluation.protocol_eval import ProtocolError, ProtocolOptions, evaluate_protocol
    from train.tasks.weights import load_task

    protocol = args.protocol or "none"
    try:
        bad = [s for s in args.data if not _split(s)[1].endswith(".npz")]
        if bad:
            raise ConfigError(f"--protocol evaluates the field's .npz files; {bad} are not (evaluate shards "
                              "in a separate run)")
        device = resolve_device(args.device)
        loaded = load_task(args.checkpoint, trust=getattr(args, "trust_checkpoint", False))
        task = loaded.task
        task.eval_decoded_input = bool(args.decoded_keypoints)
        jreg = None
        if args.j_regressor:
            try:
                jreg = np.load(args.j_regressor, allow_pickle=False).astype(np.float64)
            except (OSError, ValueError) as e:
                raise ConfigError(f"{args.j_regressor}: cannot read the regressor ({e})") from None
        opts = ProtocolOptions(protocol, args.frontal_camera, args.batch_size, jreg,
                               _smpl_loader(args.smpl_model) if args.smpl_model else None, args.device,
                               progress=not getattr(args, "quiet", False))
        assets = getattr(task, "assets", None)
        sources = []
        for spec in args.data:
            name, path = _split(spec)
            if not Path(path).exists():
                raise ConfigError(f"{path!r} does not exist")
            sources.append((name, SpinNpzSource(
                path, name, keypoint_names=getattr(assets, "keypoint_names", None), image_root=args.image_root or "",
                image_size=loaded.image_size, max_samples=args.max_samples, joint_order=args.joint_order)))
        task.to(device)
        results = [evaluate_protocol(task, src, opts, name) for name, src in sources]
    except (ConfigError, CheckpointError, SpinFileError, ProtocolError, DeviceError, OSError) as e:
        print(f"xformer eval: {e}", file=sys.stderr)
        return 2
    out = {"checkpoint": str(loaded.path), "step": loaded.step, "protocol": protocol,
           "image_root": args.image_root, "decoded_keypoints": bool(args.decoded_keypoints), "results": results}
    print(f"{loaded.path} (step {loaded.step}), protocol {protocol}, mm (PCK / AUC in %)")
    print(_format(results))
    if args.json:
        from synth.atomic_io import write_atomic

        write_atomic(args.json, json.dumps(out, indent=2) + "\n")
        print(f"written {args.json}")
    return 0
