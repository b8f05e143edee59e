"""Where the time goes, per step, single-threaded (best of --rounds, wall clock):

    python benchmarks/breakdown.py layer [--model PATH|open] [--batch 64]
    python benchmarks/breakdown.py generate [--model open] [--vertices float16|none] [--samples 4096]
                                            [--source procedural|cmu|amass] [--noise-model detector]

``layer``: the full-mesh forward of ``BodyModel`` split into its steps (the same calls
``smpl_layer.lbs`` makes, timed one by one), us per body. Default model: the random
SMPL-sized one of bench_smpl.py (6,890 vertices, 207 pose correctives).
``generate``: one shard written in this process as a worker writes it, with the motion
source, the body layer, the float16 rounding, the HDF5 writes and the close (the fsync,
sha256 and rename are the parent process's work) timed by wrapping those functions;
"sample math" is the rest of ``make_samples`` (orientation, camera fit, jitter, noise),
us per sample.
"""
import single_thread  # noqa: F401 - first: one BLAS thread before numpy is imported

# isort: split
import argparse  # noqa: E402
import os  # noqa: E402
import shutil  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections import defaultdict  # noqa: E402

import numpy as np  # noqa: E402


def load_average():
    return os.getloadavg()[0]


def layer_steps(model, pose, betas, trans):
    """One full-mesh forward, step by step; returns {step: seconds}."""
    from smpl_layer import lbs
    from smpl_layer.lbs import BATCH_CHUNK, TRANSFORM_CHUNK, _scratch
    clock = time.perf_counter
    t = {}
    c = clock()
    pose, betas, trans = model._inputs(pose, betas, trans)
    t["input checks"], c = clock() - c, clock()
    rot = lbs.pose_to_rotmats(pose, model.num_joints)
    t["Rodrigues"], c = clock() - c, clock()
    rest = model.rest_joints(betas)
    t["rest joints"], c = clock() - c, clock()
    joints, A = lbs.forward_kinematics(rot, rest, model.parents, model._runs)
    t["forward kinematics"], c = clock() - c, clock()
    coef = lbs.blend_coefficients(betas, rot if model.posedirs is not None else None)
    t["blend coefficients"] = clock() - c
    tr = trans.astype(np.float32)
    M, Wt = model._full.M, model._full.Wt
    B, K, V = len(pose), coef.shape[1], Wt.shape[1]
    out = np.empty((B, V, 3), np.float32)
    for k in ("blend GEMM", "transform GEMM", "multiply", "sum", "interleave + trans"):
        t[k] = 0.0
    for s in range(0, B, BATCH_CHUNK):
        e = min(s + BATCH_CHUNK, B)
        c = clock()
        vp = np.matmul(coef[s:e], M[:K], out=_scratch("blend", (e - s, 3 * V))).reshape(e - s, 1, 3, V)
        t["blend GEMM"] += clock() - c
        for s2 in range(s, e, TRANSFORM_CHUNK):
            e2 = min(s2 + TRANSFORM_CHUNK, e)
            c = clock()
            T = np.matmul(A[12 * s2:12 * e2], Wt, out=_scratch("transforms", (12 * (e2 - s2), V)))
            T = T.reshape(e2 - s2, 3, 4, V)
            t["transform GEMM"], c = t["transform GEMM"] + clock() - c, clock()
            T[:, :, :3] *= vp[s2 - s:e2 - s]
            t["multiply"], c = t["multiply"] + clock() - c, clock()
            acc = lbs.sum_transform_columns(T)
            t["sum"], c = t["sum"] + clock() - c, clock()
            dst = out[s2:e2]
            for k in range(3):
                np.add(acc[:, k], tr[s2:e2, k:k + 1], out=dst[:, :, k])
            t["interleave + trans"] += clock() - c
    c = clock()
    j = joints.astype(np.float32)
    j += tr[:, None]
    t["joints out"] = clock() - c
    return t


def run_layer(args):
    from benchmarks.bench_smpl import make_model
    model, _ = make_model(None if args.model == "smpl-sized" else args.model)
    rng = np.random.default_rng(1)
    B = args.batch
    pose = rng.normal(0, 0.4, (B, 3 * model.num_joints)).astype(np.float32)
    betas = rng.normal(0, 1, (B, min(10, model.num_betas))).astype(np.float32)
    trans = rng.normal(0, 1, (B, 3)).astype(np.float32)
    print(f"model {model.name}: V={model.num_vertices}, posedirs={'no' if model.posedirs is None else 'yes'}; "
          f"batch {B}; load average {load_average():.1f}")
    best = defaultdict(lambda: float("inf"))
    whole = float("inf")
    for _ in range(args.rounds):
        for k, v in layer_steps(model, pose, betas, trans).items():
            best[k] = min(best[k], v)
        c = time.perf_counter()
        model(pose, betas, trans)
        whole = min(whole, time.perf_counter() - c)
    print("| step | us/body |\n|---|---|")
    for k, v in best.items():
        print(f"| {k} | {1e6 * v / B:.1f} |")
    print(f"| sum of the steps | {1e6 * sum(best.values()) / B:.1f} |")
    print(f"| whole call (model(pose, betas, trans)) | {1e6 * whole / B:.1f} |")
    print(f"load average at end {load_average():.1f}")


def run_generate(args):
    from synth import samples
    from synth.bodies import load_bodies
    from synth.config import GenerateConfig
    from synth.generate import worker
    from synth.generate.plan import Plan
    from synth.motion.build import build_source
    from synth.shards import writer
    cfg = GenerateConfig()
    cfg.body.model, cfg.vertices = args.model, args.vertices
    cfg.num_samples = cfg.samples_per_shard = args.samples
    cfg.source.kind = args.source
    cfg.source.procedural_sequences = max(8, args.samples // 40)  # about one pass over the motion
    cfg.noise.model = args.noise_model
    out = tempfile.mkdtemp(prefix="breakdown_")
    if args.source == "amass":  # the files bench_generate.py writes: 32 takes of 20 s at 120 fps
        from benchmarks.bench_generate import write_amass
        cfg.source.amass_root = os.path.join(out, "amass")
        write_amass(cfg.source.amass_root, files=32, frames=2400)
    spent = defaultdict(float)

    def timed(owner, name, label):
        fn = getattr(owner, name)

        def wrapper(*a, **k):
            c = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                spent[label] += time.perf_counter() - c
        setattr(owner, name, wrapper)

    try:
        source = build_source(cfg, load_bodies(cfg.body.model, False, cfg.body.keypoints), out)
        plan = Plan.build(source.sequences(), cfg.source.fps, cfg.num_samples, cfg.samples_per_shard)
        worker.init_worker(cfg.to_dict(), source, plan, out, None)
        model_cls = type(worker._STATE["bodies"].neutral)
        timed(type(source), "load_many", "motion source")
        timed(samples, "make_samples", "make_samples")
        timed(model_cls, "__call__", "body layer")
        timed(model_cls, "keypoints", "body layer")
        timed(samples, "input_keypoints", "input keypoints")
        timed(writer, "storage_array", "float16 rounding")
        timed(writer.ShardWriter, "write", "HDF5 writes")
        timed(writer.ShardWriter, "close_unpublished", "close (the parent fsyncs, hashes, renames)")
        worker.make_samples = samples.make_samples
        best, total = None, float("inf")
        for _ in range(args.rounds):
            spent.clear()
            c = time.perf_counter()
            rec = worker.generate_shard(0)
            wall = time.perf_counter() - c
            # the parent publishes a worker's shard (its own process, not timed here); unlinking it
            # keeps the next round from truncating a file still being written back
            os.remove(rec["tmp"])
            if wall < total:
                total, best = wall, dict(spent)
        steps = {"motion source": best["motion source"], "body layer": best["body layer"],
                 f"input keypoints (noise model {args.noise_model})": best["input keypoints"],
                 "sample math": best["make_samples"] - best["body layer"] - best["input keypoints"],
                 "float16 rounding": best.get("float16 rounding", 0.0),
                 "HDF5 writes": best["HDF5 writes"] - best.get("float16 rounding", 0.0),
                 "close (the parent fsyncs, hashes, renames)": best["close (the parent fsyncs, hashes, renames)"]}
        steps["other (plan, gender codes, writer set-up)"] = total - sum(steps.values())
        n = args.samples
        print(f"model {args.model}, vertices {args.vertices}, {n} samples in one shard, {args.source} source, "
              f"noise model {args.noise_model}; "
              f"load average {load_average():.1f}")
        print("| step | us/sample | share |\n|---|---|---|")
        for k, v in steps.items():
            print(f"| {k} | {1e6 * v / n:.1f} | {100 * v / total:.0f}% |")
        print(f"| whole shard | {1e6 * total / n:.1f} | 100% |")
        print(f"load average at end {load_average():.1f}")
    finally:
        shutil.rmtree(out, ignore_errors=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", choices=["layer", "generate"])
    ap.add_argument("--model", default=None,
                    help="layer: smpl-sized (default) | open | a file; generate: open (default)")
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--vertices", default="float16", choices=["float16", "float32", "none"])
    ap.add_argument("--samples", type=int, default=4096, help="generate: samples in the shard")
    ap.add_argument("--source", default="procedural", choices=["procedural", "cmu", "amass"],
                    help="generate: motion source")
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--noise-model", default="gaussian", choices=["none", "gaussian", "detector"],
                    help="generate: input corruption (gaussian with its defaults: the paper's exact inputs)")
    args = ap.parse_args()
    if args.what == "layer":
        args.model = args.model or "smpl-sized"
        run_layer(args)
    else:
        args.model = args.model or "open"
        run_generate(args)


if __name__ == "__main__":
    main()
