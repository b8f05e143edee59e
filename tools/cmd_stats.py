"""`xformer stats DIR --out stats.png`: histograms of a dataset (rotation, keypoints in the
crop, camera scale, betas, per-keypoint visibility, samples per source), numbers printed."""
import json
import os
import sys

import numpy as np

from synth.shards.check import SHA256_MODES

FIELDS = ("global_rotation", "keypoints_2d", "keypoints_2d_target", "camera", "betas", "source_id")


def add_arguments(p):
    p.add_argument("path", metavar="DIR", help="a dataset folder (or one shard)")
    p.add_argument("--out", required=True, help="output PNG")
    p.add_argument("--json", default=None, help="also write the numbers as JSON here")
    p.add_argument("--max-samples", type=int, default=None,
                   help="read at most this many samples, spread over the shards (default: all)")
    p.add_argument("--top-sources", type=int, default=20, help="sources listed and plotted (default 20)")
    p.add_argument("--skip-bad", action="store_true", help="leave out shards that fail the start-up check")
    p.add_argument("--sha256", choices=SHA256_MODES, default="auto",
                   help="hash shards against the manifest: auto (data up to 1 GiB), always, never")


def _fail(msg):
    print(f"xformer stats: error: {msg}", file=sys.stderr)
    return 2


def load(path, max_samples=None, progress=False):
    """Concatenated small per-sample arrays of all shards (source ids made global), the
    global source table, and the first shard's attributes."""
    import h5py

    from synth.shards.reader import list_shards, read_attrs
    shards = [p for p, _ in list_shards(path)]
    if not shards:
        raise ValueError("no shards found")
    attrs = read_attrs(shards[0])
    counts = [n if n is not None else int(read_attrs(p)["num_samples"]) for p, n in list_shards(path)]
    keep = None
    if max_samples is not None and max_samples < sum(counts):
        frac = max_samples / sum(counts)
        keep = [max(1, int(round(c * frac))) for c in counts]
    parts = {k: [] for k in FIELDS}
    sources, index = [], {}
    from synth.progress import progress_bar

    for si, p in enumerate(progress_bar(shards, desc="stats", unit="shard", enabled=progress)):
        with h5py.File(p, "r") as f:
            missing = [k for k in FIELDS if k not in f]
            if missing:
                raise ValueError(f"{p}: missing dataset(s) {missing}")
            n = f["camera"].shape[0]
            sel = slice(None) if keep is None else np.linspace(0, n - 1, min(keep[si], n)).round().astype(int)
            table = f["sources"].asstr()[()]
            remap = np.array([index.setdefault(s, len(index)) for s in table], np.int64)
            for s in table:
                if index[s] == len(sources):
                    sources.append(s)
            for k in FIELDS:
                a = f[k][()][sel]
                parts[k].append(remap[a] if k == "source_id" else a)
    arrays = {k: np.concatenate(v) for k, v in parts.items()}
    return arrays, sources, attrs, len(shards)


def run(args):
    from tools import shard_stats
    if not os.path.exists(args.path):
        return _fail(f"{args.path}: no such file or folder")
    if args.max_samples is not None and args.max_samples < 1:
        return _fail("--max-samples must be >= 1")
    from synth.shards.check import checked_shards
    try:
        shards = checked_shards(args.path, FIELDS, args.skip_bad, args.sha256, log=lambda m: print(m, file=sys.stderr))
        arrays, sources, attrs, nshards = load(shards, args.max_samples, progress=not args.quiet)
    except (OSError, ValueError, KeyError) as e:
        return _fail(f"{args.path}: {e}")
    crop = int(attrs["crop_size"])
    names = list(attrs["keypoint_names"])
    stats = shard_stats.compute(arrays, crop, names, sources)
    stats["num_shards"] = nshards
    for line in shard_stats.report(stats, args.top_sources):
        print(line)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    title = (f"{os.path.basename(os.path.abspath(args.path))}: {stats['num_samples']} samples in {nshards} "
             f"shard(s), {attrs.get('keypoint_set')}, body {attrs.get('body_model')}")
    shard_stats.figure(arrays, stats, crop, names, sources, args.out, title=title, top_sources=args.top_sources)
    print(f"wrote {args.out}")
    if args.json:
        from synth.atomic_io import write_atomic
        write_atomic(args.json, json.dumps(stats, indent=1))
        print(f"wrote {args.json}")
    return 0
