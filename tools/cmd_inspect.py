"""`xformer inspect SHARD_OR_DIR --out sheet.png`: a contact sheet of samples, or a GIF of
consecutive frames of one sequence (`--format gif`)."""
import os
import sys

import numpy as np

from synth.shards.check import SHA256_MODES

REQUIRED = ("keypoints_2d", "keypoints_2d_target", "keypoints_3d", "camera", "source_id", "frame_index")


def add_arguments(p):
    p.add_argument("path", metavar="SHARD_OR_DIR", help="a shard (.h5) or a dataset folder")
    p.add_argument("--out", required=True, help="output image (.png, or .gif with --format gif)")
    sel = p.add_mutually_exclusive_group()
    sel.add_argument("--indices", type=int, nargs="+", metavar="I",
                     help="global sample indices (default: the first --random samples, spread evenly); "
                          "with --format gif, the first index starts the run")
    sel.add_argument("--random", type=int, metavar="N", help="N random samples (see --seed)")
    p.add_argument("--num", type=int, default=6, help="samples shown when neither --indices nor --random is given")
    p.add_argument("--seed", type=int, default=0, help="seed of --random (default 0)")
    p.add_argument("--format", choices=("png", "gif"), default=None,
                   help="png: contact sheet (default); gif: consecutive frames of one sequence")
    p.add_argument("--frames", type=int, default=24, help="frames in a GIF (default 24)")
    p.add_argument("--fps", type=float, default=8.0, help="GIF frame rate (default 8)")
    p.add_argument("--panel", type=int, default=None, help="panel size in pixels (default: the crop size, at most 256)")
    p.add_argument("--model", default=None,
                   help="body model for the mesh panels (default: the model named in the shard's config)")
    p.add_argument("--skip-bad", action="store_true", help="leave out shards that fail the start-up check")
    p.add_argument("--sha256", choices=SHA256_MODES, default="auto",
                   help="hash shards against the manifest: auto (data up to 1 GiB), always, never")


def _fail(msg):
    print(f"xformer inspect: error: {msg}", file=sys.stderr)
    return 2


def _faces(ds, override):
    """Faces of the dataset's body model, or (None, reason)."""
    from smpl_layer import BodyModel
    spec = override
    if spec is None:
        cfg = ds.attrs.get("config") or {}
        spec = (cfg.get("body") or {}).get("model") or ds.attrs.get("body_model")
    try:
        m = BodyModel.load(spec)
    except Exception as e:  # noqa: BLE001 - any load failure just disables the mesh panels
        return None, f"cannot load body model {spec!r} ({e}); pass --model"
    if m.sha256 != ds.attrs.get("body_model_sha256") and override is None:
        return m.faces, f"note: body model {spec!r} differs from the shard's (sha256); meshes use its faces"
    return m.faces, None


def _select(ds, args):
    n = len(ds)
    if args.indices:
        bad = [i for i in args.indices if not -n <= i < n]
        if bad:
            raise ValueError(f"indices {bad} out of range for {n} samples")
        return [i % n for i in args.indices]
    if args.random is not None:
        if args.random < 1:
            raise ValueError("--random needs N >= 1")
        rng = np.random.default_rng(args.seed)
        return sorted(rng.choice(n, size=min(args.random, n), replace=False).tolist())
    k = max(1, min(args.num, n))
    return np.linspace(0, n - 1, k).round().astype(int).tolist()


def _gif_indices(ds, start, frames):
    """``start`` and the following samples of the same sequence, in frame order."""
    first = ds[start]
    out = [start]
    i = start + 1
    while len(out) < frames and i < len(ds):
        s = ds[i]
        if s["source"] != first["source"]:
            break
        out.append(i)
        i += 1
    return out


def _sample(ds, i):
    from synth.shards.images import decode_jpeg
    s = ds[i]
    out = {k: s.get(k) for k in ("keypoints_2d", "keypoints_2d_target", "keypoints_3d", "camera", "silhouette")}
    v = s.get("vertices")
    out["vertices"] = None if v is None else np.asarray(v, np.float32)
    if s.get("images") is not None:
        out["image"] = decode_jpeg(s["images"])
    out["caption"] = f"#{s['index']}  {s['source']}  frame {int(s['frame_index'])}"
    return out


def _columns(sample, have_faces):
    cols = ["keypoints", "silhouette"]
    if sample["vertices"] is not None and have_faces:
        cols += ["mesh", "side"]
    if sample.get("image") is not None:
        cols.append("image")
    return cols


def run(args):
    from synth.shards.check import checked_shards
    from synth.shards.reader import ShardDataset
    from tools import contact_sheet
    fmt = args.format or ("gif" if str(args.out).lower().endswith(".gif") else "png")
    if not os.path.exists(args.path):
        return _fail(f"{args.path}: no such file or folder")
    try:
        ds = ShardDataset(checked_shards(args.path, REQUIRED, args.skip_bad, args.sha256,
                                         log=lambda m: print(m, file=sys.stderr)))
        if len(ds) == 0:
            return _fail(f"{args.path}: no samples")
        idx = _select(ds, args)
    except (OSError, ValueError, KeyError) as e:
        return _fail(f"{args.path}: {e}")
    if fmt == "gif":
        if args.frames < 1:
            return _fail("--frames must be >= 1")
        idx = _gif_indices(ds, idx[0], args.frames)
    faces, note = _faces(ds, args.model)
    if note:
        print(note, file=sys.stderr)
    crop = ds.crop_size
    panel = args.panel or min(crop, 256)
    names, kset = ds.keypoint_names, ds.attrs.get("keypoint_set")
    from synth.progress import progress_bar

    samples = []
    for i in progress_bar(idx, desc="read", unit="sample", enabled=not args.quiet):
        try:
            samples.append(_sample(ds, i))
        except (OSError, KeyError, ValueError) as e:  # broke after the check
            s, j = ds.locate(i)
            return _fail(f"{ds.shards[s]}: sample {j} cannot be read ({type(e).__name__}: {e})")
    if any(s["silhouette"] is None for s in samples) and faces is None:
        print("note: no stored silhouettes and no body model: silhouette panels are empty", file=sys.stderr)
    cols = _columns(samples[0], faces is not None)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    from PIL import Image

    from synth.atomic_io import atomic_open
    if fmt == "png":
        title = f"{os.path.basename(os.path.abspath(args.path))}: {len(ds)} samples, crop {crop}"
        img = contact_sheet.sheet(samples, cols, names, kset, crop, panel, faces, title=title)
        with atomic_open(args.out, "wb") as f:
            Image.fromarray(img).save(f, format="PNG")
        print(f"wrote {args.out} ({img.shape[1]}x{img.shape[0]}, {len(samples)} samples: {idx})")
    else:
        frames = [contact_sheet.frame_strip(s, cols, names, kset, crop, panel, faces)
                  for s in progress_bar(samples, desc="frames", unit="frame", enabled=not args.quiet)]
        ims = [Image.fromarray(f) for f in frames]
        with atomic_open(args.out, "wb") as f:
            ims[0].save(f, format="GIF", save_all=True, append_images=ims[1:],
                        duration=int(round(1000 / args.fps)), loop=0)
        print(f"wrote {args.out} ({frames[0].shape[1]}x{frames[0].shape[0]}, {len(frames)} frames of "
              f"one sequence: samples {idx[0]}-{idx[-1]})")
    return 0
