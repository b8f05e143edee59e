"""`xformer predict [CHECKPOINT|default] --keypoints FILE.json --out DIR`: 3D bodies from a user's 2D keypoints.

Reads COCO / COCO-WholeBody keypoint annotations or results lists, AlphaPose results,
MMPose 1.x inferencer JSON (image or video) or OpenPose per-image JSON (a file or a
folder; train/data/keypoint_files.py tells them apart), predicts every person with enough
keypoints and writes ``DIR/predictions.npz`` (``image_id``, ``person``, ``bbox``,
``joints_3d``, ``vertices``, ``camera``, ``keypoints_2d``; see train/predict.py),
``DIR/skipped.json`` (every person not predicted, and why), with ``--meshes`` one
mesh file per person and with ``--overlays`` one PNG per image (the images of ``--images``,
else those beside the keypoint file).
With ``--images`` and a checkpoint that has the image branch, the image crops go
through it too (fused output).
"""
import json
import sys
import time
from pathlib import Path


def add_arguments(p):
    p.add_argument("checkpoint", nargs="?", default="default",
                   help="checkpoint file, run folder, or 'default' (the checkpoint shipped with the package)")
    p.add_argument("--keypoints", required=True, metavar="FILE.json",
                   help="COCO / COCO-WholeBody annotations or results, AlphaPose results, MMPose 1.x "
                        "inferencer JSON, OpenPose JSON (a file, or a folder of per-image files)")
    p.add_argument("--images", metavar="DIR", help="folder of the images (image branch, overlays)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--meshes", choices=["obj", "glb"], help="write one mesh file per person")
    p.add_argument("--overlays", action="store_true", help="write one PNG per image with the meshes over it")
    p.add_argument("--min-keypoints", type=int, default=6, help="skip persons with fewer labelled keypoints")
    p.add_argument("--keypoint-threshold", type=float, default=0.3,
                   help="detector keypoint scores below this count as missing")
    p.add_argument("--min-score", type=float, default=0.0, help="skip persons with a lower person score")
    p.add_argument("--box-from", choices=["file", "keypoints"], default="keypoints",
                   help="crop around the keypoints' box (the framing of the training data; measured in "
                        "docs/training.md) or the file's box (the keypoints' where it has none)")
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0 = torch's default)")
    p.add_argument("--device", default="cpu", help="where the network runs: cpu, cuda, cuda:N or mps (where this "
                                                   "torch has them)")


def _fail(msg):
    print(f"xformer predict: {msg}", file=sys.stderr)
    return 2


def run(args):
    import torch

    from train.checkpoint import CheckpointError
    from train.config import ConfigError
    from train.data.image_folder import IMAGE_SUFFIXES, ImageFolder
    from train.data.keypoint_files import KeypointFileError, read_keypoint_file, select_persons
    from train.devices import DeviceError, resolve_device
    from train.predict import PredictConfig, check_predictable, predict_persons
    from train.weights import load_task

    if args.overlays and not args.images:
        # the images may sit beside the keypoint file (the shipped example's does)
        beside = Path(args.keypoints) if Path(args.keypoints).is_dir() else Path(args.keypoints).parent
        if not any(p.suffix.lower() in IMAGE_SUFFIXES for p in beside.glob("*")):
            return _fail(f"--overlays needs --images DIR (no images beside {args.keypoints})")
        args.images = str(beside)
    if args.min_keypoints < 1 or args.batch_size < 1:
        return _fail("--min-keypoints and --batch-size must be >= 1")
    if args.threads:
        torch.set_num_threads(args.threads)
    cfg = PredictConfig(batch_size=args.batch_size, min_keypoints=args.min_keypoints,
                        keypoint_threshold=args.keypoint_threshold, min_score=args.min_score,
                        box_from=args.box_from, progress=not args.quiet)
    try:
        device = resolve_device(args.device)
        persons = read_keypoint_file(args.keypoints)
        images = ImageFolder(args.images) if args.images else None
        loaded = load_task(args.checkpoint)
        check_predictable(loaded.task)
        loaded.task.to(device)
    except (KeypointFileError, CheckpointError, ConfigError, DeviceError, OSError, ValueError) as e:
        return _fail(e)

    sel = select_persons(persons, cfg.min_keypoints, cfg.keypoint_threshold, cfg.min_score, cfg.box_from)
    t0 = time.perf_counter()
    preds, failed = predict_persons(loaded.task, persons, sel, cfg, images, loaded.image_size)
    dt = time.perf_counter() - t0
    out = Path(args.out)
    preds.save(out / "predictions.npz")
    skipped = [{"image_id": persons.image_id[r], "person": int(persons.person[r]), "reason": why}
               for r, why in sel.skipped_rows + failed]
    faces = loaded.task.assets.faces.numpy()
    if args.meshes:
        from train.predict_outputs import write_meshes

        write_meshes(preds, faces, out / "meshes", args.meshes)
    overlay_failed = []
    if args.overlays:
        from train.predict_outputs import write_overlays

        _, overlay_failed = write_overlays(preds, persons, faces, images, out / "overlays", cfg.box_scale)
    from train.atomic_io import write_atomic

    write_atomic(out / "skipped.json", json.dumps({"skipped": skipped, "overlays_not_written": [
        {"image": lbl, "reason": why} for lbl, why in overlay_failed]}, indent=1) + "\n")
    reasons = {}
    for s in skipped:
        reasons[s["reason"]] = reasons.get(s["reason"], 0) + 1
    why = " (" + ", ".join(f"{n} {r}" for r, n in sorted(reasons.items())) + ")" if reasons else ""
    has_image_branch = bool(getattr(getattr(loaded.task, "xcfg", None), "use_image", False))
    branch = "fused (keypoints + image)" if images is not None and has_image_branch else "keypoint branch"
    rate = f", {len(preds) / dt:.0f} persons/s" if len(preds) and dt > 0 else ""
    print(f"{persons.format} {args.keypoints}: predicted {len(preds)} persons, skipped {len(skipped)}{why}; "
          f"{branch}{rate}")
    if overlay_failed:
        print(f"overlays: {len(overlay_failed)} images not written (listed in skipped.json)")
    print(f"written {out / 'predictions.npz'}")
    return 0
