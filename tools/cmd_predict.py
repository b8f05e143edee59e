"""`xformer predict [CHECKPOINT|default] --keypoints FILE.json --out DIR`: 3D bodies from a user's 2D keypoints.

Reads COCO / COCO-WholeBody keypoint annotations or results lists, AlphaPose results,
MMPose 1.x inferencer JSON (image or video) or OpenPose per-image JSON (a file or a
folder; train/data/keypoint_files.py tells them apart), predicts every person with enough
keypoints and writes ``DIR/predictions.npz`` (``image_id``, ``person``, ``bbox``,
``joints_3d``, ``vertices``, ``camera``, ``keypoints_2d``; see train/predict/persons.py),
``DIR/skipped.json`` (every person not predicted, and why), with ``--meshes`` one
mesh file per person and with ``--overlays`` one PNG per image (the images of ``--images``,
else those beside the keypoint file).
With ``--images`` and a checkpoint that has the image branch, the image crops go
through it too (fused output).

With ``--sequence`` the input is the frames of one video (an OpenPose folder, one
file per frame in name order, or a COCO results list whose image ids are the frames);
persons are linked across frames (the file's ``track_id``, else box overlap) and each
track is written as ``DIR/tracks/<track>_poses.npz`` (AMASS) and, with ``--export
bvh``, ``DIR/tracks/<track>.bvh`` (see train/predict/track_outputs.py and docs/training.md).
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
    _add_sequence_arguments(p)
    _add_view_arguments(p)


def _add_sequence_arguments(p):
    g = p.add_argument_group("sequences (the input is the frames of one video)")
    g.add_argument("--sequence", action="store_true",
                   help="link persons across frames and write one motion file per track under DIR/tracks")
    g.add_argument("--fps", type=float, default=30.0, help="the video's frame rate (default 30)")
    g.add_argument("--smooth", action="store_true", help="One-Euro filter the tracks' pose, shape and translation")
    g.add_argument("--smooth-min-cutoff", type=float, default=0.5, help="One-Euro cutoff at rest, Hz (default 0.5)")
    g.add_argument("--smooth-beta", type=float, default=4.0, help="One-Euro speed coefficient (default 4)")
    g.add_argument("--export", choices=["bvh"], action="append", default=[],
                   help="also write each track as BVH (the AMASS npz is always written)")
    g.add_argument("--track-iou", type=float, default=0.3,
                   help="box overlap (IoU) below which a detection is not a track's person (default 0.3)")
    g.add_argument("--track-max-gap", type=int, default=10,
                   help="frames a track waits for its person to reappear (default 10)")
    g.add_argument("--focal-px", type=float, default=1000.0,
                   help="nominal focal length of the video's camera, pixels: the tracks' depth (default 1000)")


def _add_view_arguments(p):
    g = p.add_argument_group("overlays and meshes")
    g.add_argument("--no-overlay-keypoints", dest="overlay_keypoints", action="store_false",
                   help="overlays: the meshes only (default: the input and the re-projected 2D keypoints too)")
    g.add_argument("--side-view", action="store_true",
                   help="overlays: add a panel with the meshes turned by 90 degrees about the vertical axis")
    g.add_argument("--up", choices=["camera", "y"], default="camera",
                   help="meshes: camera frame (default: x right, y down, z forward) or y up (x right, y up, "
                        "z towards the camera) for viewers")


def _fail(msg):
    print(f"xformer predict: {msg}", file=sys.stderr)
    return 2


def run(args):
    import torch

    from train.config import ConfigError
    from train.data.image_folder import IMAGE_SUFFIXES, ImageFolder
    from train.data.keypoint_files import KeypointFileError, read_keypoint_file, select_persons
    from train.engine.checkpoint import CheckpointError
    from train.engine.devices import DeviceError, resolve_device
    from train.predict.persons import PredictConfig, check_predictable, predict_persons
    from train.tasks.weights import load_task

    if args.overlays and not args.images:
        # the images may sit beside the keypoint file (the shipped example's does)
        beside = Path(args.keypoints) if Path(args.keypoints).is_dir() else Path(args.keypoints).parent
        if not any(p.suffix.lower() in IMAGE_SUFFIXES for p in beside.glob("*")):
            return _fail(f"--overlays needs --images DIR (no images beside {args.keypoints})")
        args.images = str(beside)
    if args.min_keypoints < 1 or args.batch_size < 1:
        return _fail("--min-keypoints and --batch-size must be >= 1")
    bad = _check_sequence_and_view_arguments(args)
    if bad:
        return _fail(bad)
    if args.threads:
        torch.set_num_threads(args.threads)
    cfg = PredictConfig(batch_size=args.batch_size, min_keypoints=args.min_keypoints,
                        keypoint_threshold=args.keypoint_threshold, min_score=args.min_score,
                        box_from=args.box_from, progress=not args.quiet)
    try:
        device = resolve_device(args.device)
        persons = read_keypoint_file(args.keypoints)
        images = ImageFolder(args.images) if args.images else None
        frames = _sequence_frames(args, persons)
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
        from train.predict.outputs import write_meshes

        write_meshes(preds, faces, out / "meshes", args.meshes, up=args.up)
    overlay_failed = []
    if args.overlays:
        from train.predict.outputs import write_overlays

        _, overlay_failed = write_overlays(preds, persons, faces, images, out / "overlays", cfg.box_scale,
                                           keypoints=args.overlay_keypoints, side_view=args.side_view)
    tracks = _write_tracks(args, loaded.task, preds, persons, frames, cfg.box_scale, out) if args.sequence else None
    from synth.atomic_io import write_atomic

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
    if tracks is not None:
        print(f"tracks: {len(tracks)} ({', '.join(f'{m.name} {len(m.frames)} frames' for m in tracks[:6])}"
              f"{' ...' if len(tracks) > 6 else ''}) in {out / 'tracks'}")
    print(f"written {out / 'predictions.npz'}")
    return 0


def _check_sequence_and_view_arguments(args):
    seq_only = [f for f, on in (("--smooth", args.smooth), ("--export", args.export)) if on]
    if seq_only and not args.sequence:
        return f"{' and '.join(seq_only)} need --sequence"
    view_only = [f for f, on in (("--side-view", args.side_view), ("--no-overlay-keypoints",
                                                                   not args.overlay_keypoints)) if on]
    if view_only and not args.overlays:
        return f"{' and '.join(view_only)} need --overlays"
    if args.up != "camera" and not args.meshes:
        return "--up needs --meshes obj|glb"
    if not (args.fps > 0 and args.focal_px > 0 and args.smooth_min_cutoff > 0 and args.smooth_beta >= 0):
        return "--fps, --focal-px and --smooth-min-cutoff must be > 0 and --smooth-beta >= 0"
    if not 0 <= args.track_iou <= 1 or args.track_max_gap < 1:
        return "--track-iou must be in [0, 1] and --track-max-gap >= 1"
    return None


def _sequence_frames(args, persons):
    if not args.sequence:
        return None
    from train.predict.sequence import sequence_frames

    return sequence_frames(args.keypoints, persons)


def _write_tracks(args, task, preds, persons, frames, box_scale, out):
    from train.predict.smoothing import OneEuroConfig
    from train.predict.track_motion import TrackConfig
    from train.predict.track_outputs import SequenceConfig, write_tracks
    from train.predict.tracking import TrackerConfig

    body = task.body  # the body model the poses and betas are of
    smooth = OneEuroConfig(args.smooth_min_cutoff, args.smooth_beta) if args.smooth else None
    cfg = SequenceConfig(TrackerConfig(args.track_iou, args.track_max_gap),
                         TrackConfig(args.fps, args.focal_px, box_scale, smooth), "bvh" in args.export)
    return write_tracks(preds, persons, frames, body, out / "tracks", cfg)
