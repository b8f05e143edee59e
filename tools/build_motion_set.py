"""Build a motion-set file (``synth.motion.motion_file``) from a folder of BVH files.

    python -m tools.build_motion_set BVH_DIR --out FILE [--fps 30] [--skeleton auto]
        [--name NAME] [--licence FILE] [--acknowledgement TEXT] [--description TEXT]
        [--val-every 8 --val-offset 3] [--test-folders 02,08] [--pose-dtype auto|float16|float32] [--strict]

Every ``*.bvh`` under BVH_DIR (sorted) is retargeted to SMPL-24 by ``synth.motion.bvh.load_bvh_smpl``
and resampled by time to ``--fps`` (sample k at k / fps from the first frame takes the nearest
frame; a file slower than that keeps its own rate). Clip names are the relative paths without
``.bvh``. Two held-out sets: whole subjects, the folders named by ``--test-folders`` (split
``test``: people, capture days and motions the training data never saw), and whole clips of the
other subjects: within each folder, in sorted order, clip i is ``val`` when i mod ``--val-every``
== ``--val-offset`` (spread over subjects and their motions).
Files that cannot be read are reported and skipped (listed in the metadata); ``--strict``
stops instead. The metadata records the command, date, versions, the source files' sha256,
the licence text and acknowledgement, the split rule and the float16 error on the open model.
"""
from __future__ import annotations

import argparse
import datetime
import os
import shlex
import sys
import time

import numpy as np

DEFAULT_FPS = 30.0
VAL_EVERY, VAL_OFFSET = 8, 3


def clip_name(rel):
    return rel[:-4] if rel.lower().endswith(".bvh") else rel


def held_out_split(names, every=VAL_EVERY, offset=VAL_OFFSET, test_folders=()):
    """names (sorted) -> ["train" | "val" | "test"]: every clip of a folder in ``test_folders`` is
    test (held-out subjects); in the other folders the i-th clip is val when i % every == offset."""
    index, split = {}, []
    test_folders = set(test_folders)
    for n in names:
        folder = n.rpartition("/")[0]
        i = index.get(folder, 0)
        index[folder] = i + 1
        if folder in test_folders:
            split.append("test")
        else:
            split.append("val" if every > 0 and i % every == offset else "train")
    return split


def resample_rows(frame_index, native_fps, fps):
    """Rows of a motion with frame numbers ``frame_index`` (n,) kept when resampling by time to ``fps``.

    Sample k is at time k / fps after the first frame and takes the nearest frame
    (``synth.motion.source.subsample_frames``' rule); where frames are missing, the nearest present one.
    """
    from synth.motion.source import subsample_count, subsample_frames

    fi = np.asarray(frame_index, np.int64)
    span = int(fi[-1] - fi[0]) + 1
    want = fi[0] + subsample_frames(np.arange(subsample_count(span, native_fps, fps)), native_fps, fps, span)
    right = np.clip(np.searchsorted(fi, want), 0, len(fi) - 1)
    left = np.clip(right - 1, 0, len(fi) - 1)
    rows = np.where(np.abs(fi[left] - want) < np.abs(fi[right] - want), left, right)
    return np.unique(rows)


def convert(root, files, fps, skeleton, strict, log):
    """BVH files -> (clips, skipped [{path, reason}], skeletons {rel: name}); clip splits set later."""
    from synth.motion.bvh import load_bvh_smpl
    from synth.motion.motion_file import Clip

    clips, skipped, skeletons = [], [], {}
    for rel in files:
        path = os.path.join(root, rel)
        try:
            m = load_bvh_smpl(path, skeleton=skeleton)
            if len(m.pose) == 0:
                raise ValueError("no frames")
        except Exception as e:  # noqa: BLE001 - a file that cannot be converted is reported and skipped
            reason = f"{type(e).__name__}: {e}"
            if strict:
                raise SystemExit(f"build_motion_set: error: {path}: {reason}") from None
            log(f"skipped {path}: {reason}")
            skipped.append({"path": rel, "reason": reason.replace(root + os.sep, "")})  # no local paths
            continue
        rows = resample_rows(m.frame_index, float(m.fps), fps)
        clips.append(Clip(clip_name(rel), min(fps, float(m.fps)), np.asarray(m.pose, np.float32)[rows],
                          np.asarray(m.trans, np.float32)[rows], "train", rel, float(m.fps),
                          np.asarray(m.frame_index, np.int64)[rows]))
        skeletons[rel] = str(m.skeleton)
    return clips, skipped, skeletons


def choose_dtype(pose, requested):
    """('float16' | 'float32', measured float16 error dict) for the stored pose."""
    from smpl_layer import BodyModel
    from synth.motion.motion_file import FLOAT16_MAX_MM, float16_joint_error

    err = float16_joint_error(pose, BodyModel.load("open"))
    if requested == "auto":
        requested = "float16" if err["max_mm"] <= FLOAT16_MAX_MM else "float32"
    return requested, err


def parse_args(argv=None):
    p = argparse.ArgumentParser(prog="python -m tools.build_motion_set", description=__doc__.splitlines()[0])
    p.add_argument("bvh_dir", metavar="BVH_DIR")
    p.add_argument("--out", required=True, help="the motion-set .npz to write")
    p.add_argument("--fps", type=float, default=DEFAULT_FPS, help="stored frame rate (default 30)")
    p.add_argument("--skeleton", default="auto", help="load_bvh_smpl's skeleton: auto | a built-in map | FILE.yaml")
    p.add_argument("--name", help="name of the set (default: BVH_DIR's folder name)")
    p.add_argument("--licence", metavar="FILE", help="text file with the data's licence (embedded)")
    p.add_argument("--acknowledgement", default="", help="text to cite wherever the data is used")
    p.add_argument("--description", default="", help="what the data is and where it comes from")
    p.add_argument("--val-every", type=int, default=VAL_EVERY, help="held-out period per folder (0: none)")
    p.add_argument("--val-offset", type=int, default=VAL_OFFSET, help="held-out clip index within the period")
    p.add_argument("--test-folders", default="", metavar="A,B",
                   help="folders (subjects) held out whole as split test (default: none)")
    p.add_argument("--pose-dtype", choices=["auto", "float16", "float32"], default="auto",
                   help="auto: float16 where its joint error stays under synth.motion.motion_file.FLOAT16_MAX_MM")
    p.add_argument("--strict", action="store_true", help="stop on the first file that cannot be converted")
    return p.parse_args(argv)


def main(argv=None):
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from synth import __version__
    from synth.atomic_io import sha256_file
    from synth.motion.bvh.source import find_bvh_files
    from synth.motion.motion_file import FLOAT16_MAX_MM, write_motion_set

    args = parse_args(argv)
    log = lambda msg: print(msg, file=sys.stderr)  # noqa: E731
    if not os.path.isdir(args.bvh_dir):
        print(f"build_motion_set: error: {args.bvh_dir}: not a folder", file=sys.stderr)
        return 2
    if not args.fps > 0:
        print(f"build_motion_set: error: --fps must be > 0, got {args.fps}", file=sys.stderr)
        return 2
    licence = ""
    if args.licence:
        try:
            with open(args.licence, encoding="utf-8") as f:
                licence = f.read()
        except OSError as e:
            print(f"build_motion_set: error: {args.licence}: cannot read the licence file ({e.strerror})",
                  file=sys.stderr)
            return 2
    t0 = time.time()
    root = os.path.abspath(args.bvh_dir)
    files = find_bvh_files(root)
    if not files:
        print(f"build_motion_set: error: {root}: no .bvh files", file=sys.stderr)
        return 2
    clips, skipped, skeletons = convert(root, files, args.fps, args.skeleton, args.strict, log)
    if not clips:
        print(f"build_motion_set: error: {root}: none of the {len(files)} BVH files could be converted",
              file=sys.stderr)
        return 2
    test_folders = [f for f in args.test_folders.split(",") if f]
    missing = sorted(set(test_folders) - {c.name.rpartition("/")[0] for c in clips})
    if missing:
        print(f"build_motion_set: error: --test-folders: no clips in {', '.join(missing)}", file=sys.stderr)
        return 2
    for c, s in zip(clips, held_out_split([c.name for c in clips], args.val_every, args.val_offset,
                                          test_folders)):
        c.split = s
    pose = np.concatenate([c.pose for c in clips])
    dtype, err = choose_dtype(pose, args.pose_dtype)
    name = args.name or os.path.basename(root.rstrip(os.sep))
    argv_shown = ["BVH_DIR" if a == args.bvh_dir else a for a in (sys.argv[1:] if argv is None else argv)]
    meta = {
        "name": name, "description": args.description, "licence": licence, "acknowledgement": args.acknowledgement,
        "source": {"folder": os.path.basename(root.rstrip(os.sep)), "files": len(files),
                   "sha256": {c.source: sha256_file(os.path.join(root, c.source)) for c in clips},
                   "skeletons": sorted(set(skeletons.values()))},
        "built": {"command": "python -m tools.build_motion_set " + shlex.join(argv_shown),
                  "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
                  "package_version": __version__, "numpy": np.__version__, "fps": args.fps,
                  "resampling": "by time: sample k at k / fps after the first frame takes the nearest frame"},
        "split_rule": {"rule": "the test folders' clips are test (held-out subjects); in the other folders, "
                               "sorted: clip i is val when i % every == offset",
                       "every": args.val_every, "offset": args.val_offset, "test_folders": test_folders,
                       "val": [c.name for c in clips if c.split == "val"],
                       "test": [c.name for c in clips if c.split == "test"]},
        "pose_dtype": dtype,
        "float16_error_mm": dict(err, model="open (neutral, mean shape)", threshold_max_mm=FLOAT16_MAX_MM),
        "skipped": skipped,
    }
    write_motion_set(args.out, clips, meta, dtype)
    n = {s: sum(c.split == s for c in clips) for s in ("val", "test")}
    f = {s: sum(len(c.pose) for c in clips if c.split == s) for s in ("val", "test")}
    print(f"{args.out}: {len(clips)} clips ({n['val']} val, {n['test']} test), {len(pose)} frames ({f['val']} val, "
          f"{f['test']} test) at {args.fps:g} fps, "
          f"{os.path.getsize(args.out) / 1e6:.2f} MB, pose {dtype} (float16 joint error max "
          f"{err['max_mm']:.3f} mm, mean {err['mean_mm']:.4f} mm), {len(skipped)} skipped, {time.time() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
