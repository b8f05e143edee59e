"""Generation throughput next to the body layer's own, in the same run:
`python benchmarks/bench_generate.py [--model open] [--samples 12288] [--workers 1,2]`.

Rows: samples/s end to end for vertices float16 and joints-only (no vertices), from the
procedural source, the shipped CMU motion set and AMASS-format files written for the run;
per worker (samples over the time spent inside the worker on its shards) and wall clock
(including process start-up and the manifest); MB/s written; the ratio to the layer's
single-core throughput on the path generation uses (full mesh for float16, keypoint-subset
skinning for joints-only). Then worker scaling (wall clock). Timings are best of --rounds.
"""
import single_thread  # noqa: F401 - first: one BLAS thread before numpy is imported

# isort: split
import argparse  # noqa: E402
import os  # noqa: E402
import shutil  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from benchmarks.timing import best_rate  # noqa: E402
from synth.bodies import load_bodies  # noqa: E402
from synth.config import GenerateConfig  # noqa: E402
from synth.generate import run as generate_run  # noqa: E402
from synth.generate.worker import CHUNK  # noqa: E402
from synth.motion.procedural import ProceduralSource  # noqa: E402


def layer_setup(model_spec, chunk):
    bodies = load_bodies(model_spec, False, "coco17")
    m = bodies.neutral
    mo = ProceduralSource(0, 64).load_many([(k, np.arange(4)) for k in range(64)])
    pose = np.concatenate([x.pose for x in mo])[:chunk]
    betas = np.random.default_rng(0).normal(0, 1, (len(pose), min(10, m.num_betas))).astype(np.float32)
    trans = np.zeros((len(pose), 3), np.float32)
    return m, {
        "full": lambda: best_rate(lambda: m(pose, betas, trans), len(pose), rounds=2, min_time=0.4),
        "keypoints": lambda: best_rate(lambda: m.keypoints(pose, betas, trans, "coco17", return_joints=True),
                                       len(pose), rounds=2, min_time=0.4),
    }


def write_amass(folder, files, frames, fps=120.0):
    from synth_helpers import write_smplh
    for i in range(files):
        write_smplh(Path(folder) / "CMU" / f"{i:02d}" / f"{i:02d}_01_poses.npz", n=frames, fps=fps, seed=i,
                    gender=("male", "female")[i % 2])


def run_once(cfg, workers):
    out = tempfile.mkdtemp(prefix="bench_gen_")
    try:
        return generate_run.run(cfg, out, workers=workers, progress=False, log=lambda m: None)
    finally:
        shutil.rmtree(out, ignore_errors=True)


def measure(cfg, layer, rounds):
    """Interleaved rounds of (layer rate, generation run), so both see the same machine load.

    Per-worker rate: the median over shards of samples / seconds inside the worker (the first
    shard of a worker pays its warm-up). Each figure is its best over the rounds; the ratio is
    of the two bests (not the best of the per-round ratios, which noise would bias upwards).
    """
    best = None
    for _ in range(rounds):
        ref = layer()
        res = run_once(cfg, 1)
        per_worker = float(np.median([n / s for n, s in res.shard_times]))
        row = {"ref": ref, "worker": per_worker, "wall": res.samples_written / res.wall_seconds,
               "mbs_worker": res.bytes_written / res.worker_seconds / 1e6,
               "mbs_wall": res.bytes_written / res.wall_seconds / 1e6,
               "bytes": res.bytes_written / res.samples_written, "n": res.samples_written}
        best = row if best is None else {k: max(best[k], row[k]) for k in row}  # rates: higher is better
    return best


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--model", default="open", help="body model (default: the shipped open model)")
    ap.add_argument("--samples", type=int, default=12288, help="joints-only samples per run (default 12288)")
    ap.add_argument("--vertex-samples", type=int, default=12288, help="vertices-float16 samples per run")
    ap.add_argument("--workers", default="1,2", help="worker counts for the scaling rows")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--no-amass", action="store_true")
    args = ap.parse_args()

    m, layer = layer_setup(args.model, CHUNK)
    posedirs = "yes" if m.posedirs is not None else "no"
    print(f"model {m.name}: V={m.num_vertices}, betas={m.num_betas}, posedirs={posedirs}; "
          f"{os.cpu_count()} CPUs; os.getloadavg() at start {os.getloadavg()[0]:.1f}; chunk {CHUNK}")
    print()
    print("| source | stored | samples | layer bodies/s (1 thread) | per-worker samples/s | % of layer "
          "| wall samples/s | MB/s per worker | MB/s wall | bytes/sample |")
    print("|" + "---|" * 10)
    tmp = tempfile.mkdtemp(prefix="bench_amass_")
    sources = ["procedural", "cmu"] + ([] if args.no_amass else ["amass"])
    try:
        if "amass" in sources:
            write_amass(tmp, files=32, frames=2400)  # 20 s at 120 fps each: 201 samples at 10 fps
        for src in sources:
            for stored in ("float16", "none"):
                cfg = GenerateConfig()
                cfg.body.model = args.model
                cfg.vertices = stored
                n = args.vertex_samples if stored != "none" else args.samples
                cfg.num_samples = n
                # three shards per run (the median skips the first one's warm-up), at most the default
                # 4096 samples: a shard's fixed cost (creating the file, its fsync and rename, ~40 ms
                # here) then weighs as in real runs at the defaults
                cfg.samples_per_shard = max(64, min(4096, -(-n // 3)))
                # about one pass over the motion (~40 frames per procedural sequence at 10 fps), as in
                # real use: spreading a few samples over many sequences would bill the source per sample
                cfg.source.procedural_sequences = max(8, n // 40)
                if src == "amass":
                    cfg.source.kind, cfg.source.amass_root = "amass", tmp
                elif src == "cmu":
                    cfg.source.kind = "cmu"
                path = "full mesh" if stored != "none" else "coco17 keypoints + joints"
                r = measure(cfg, layer["full" if stored != "none" else "keypoints"], args.rounds)
                what = "vertices " + stored if stored != "none" else "joints only"
                print(f"| {src} | {what} | {r['n']} | {r['ref']:,.0f} ({path}) | {r['worker']:,.0f} | "
                      f"{100 * r['worker'] / r['ref']:.0f}% | {r['wall']:,.0f} | {r['mbs_worker']:.1f} | "
                      f"{r['mbs_wall']:.1f} | {r['bytes']:,.0f} |")
        print()
        print("| workers | source | stored | samples | wall samples/s | speed-up | load average before / after |")
        print("|---|---|---|---|---|---|---|")
        base = None
        for w in [int(x) for x in args.workers.split(",")]:
            cfg = GenerateConfig()
            cfg.body.model = args.model
            cfg.vertices = "none"
            cfg.num_samples = args.samples * max(1, w)
            cfg.source.procedural_sequences = max(8, cfg.num_samples // 40)
            cfg.samples_per_shard = max(512, cfg.num_samples // (4 * w))  # 4 shards per worker
            before = os.getloadavg()[0]
            wall = max(r.samples_written / r.wall_seconds for r in (run_once(cfg, w) for _ in range(args.rounds)))
            base = base or wall
            print(f"| {w} | procedural | joints only | {cfg.num_samples} | {wall:,.0f} | {wall / base:.2f}x | "
                  f"{before:.1f} / {os.getloadavg()[0]:.1f} |")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print()
    print("per-worker: median over shards of samples / time inside the worker on the shard (motion source, sample "
          "math, body forward, HDF5 writes; the parent process fsyncs, hashes and renames the shard); "
          "wall: the whole `run` (spawning workers, AMASS scan, "
          "manifest); each figure is its best over --rounds interleaved (layer, generation) rounds.")


if __name__ == "__main__":
    main()
