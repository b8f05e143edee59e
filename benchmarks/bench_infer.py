"""Single-thread CPU inference latency of the XFormer network.

    python benchmarks/bench_infer.py                 # SMPL-sized mesh + the open body model
    python benchmarks/bench_infer.py --body smpl-sized --repeats 50 --json out.json
    python benchmarks/bench_infer.py --compile       # also torch.compile (slow to compile)

For each body mesh: the ``small`` and ``keypoint-only`` presets (the paper's
431 coarse tokens), the ready configs ``small_mixed`` (Ours-Small as the project
trains it) and ``keypoint_mocap`` (its keypoint branch; 54 coarse tokens), and
the MobileNetV3-Small backbone alone, batch 1 at 224x224, median of ``--repeats``
timed runs after warm-up, best of ``--rounds`` such rounds, with ``torch.set_num_threads(1)``, as wall time and
as CPU time of the calling thread (with one thread the CPU time is what a run
takes on an idle core; on a shared machine the wall time is inflated); eager (the network's
inference form, :func:`train.model.inference.fast_inference`) and
``torch.jit.trace`` + ``torch.jit.freeze`` of the plain network (which folds BatchNorm and the
constant template embeddings); parameters and FLOPs (torch's FlopCounterMode:
2 per multiply-add, convolutions / matmuls / attention; the sparse
up-sampling is not counted).  If ``onnx`` and ``onnxruntime`` are installed,
the full model (and the keypoint-only one) is exported, run by onnxruntime
on one thread and compared with PyTorch.

The paper reports ~27 ms (37.6 fps) with OpenVINO on one i7-8700 thread.

``smpl-sized`` is a synthetic 6890-vertex mesh (13776 faces, like SMPL):
its hierarchy is 6890 -> 1723 -> 431, the paper's token count.  ``open`` is
the project's open body model (13348 vertices; the presets' vertex counts give
13348 -> 1723 -> 431).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from train.model import (  # noqa: E402
    BodyAssets,
    KeypointInference,
    XFormer,
    XFormerInference,
    get_config,
    synthetic_body_assets,
)
from train.model.inference import fast_inference  # noqa: E402
from train.tasks.hierarchy_cache import HierarchyConfig, build_mesh_hierarchy  # noqa: E402


def _timed(call, repeats: int, warmup: int, rounds: int = 1):
    """(median wall ms, median CPU ms of this thread) of the best of ``rounds`` rounds of ``repeats``
    calls: with one thread the CPU time is what the call would take on an idle core, the wall time
    is what it took on this (maybe shared) machine; other jobs' bursts only make a round slower."""
    for _ in range(warmup):
        call()
    best = None
    for _ in range(max(1, rounds)):
        wall, cpu = [], []
        for _ in range(repeats):
            c0, t0 = time.thread_time(), time.perf_counter()
            call()
            wall.append(time.perf_counter() - t0)
            cpu.append(time.thread_time() - c0)
        got = (round(1000.0 * statistics.median(wall), 2), round(1000.0 * statistics.median(cpu), 2))
        best = got if best is None or got[0] < best[0] else best
    return best


def time_ms(fn, args, repeats: int, warmup: int, rounds: int = 1):
    with torch.inference_mode():
        return _timed(lambda: fn(*args), repeats, warmup, rounds)


def flops(module, args) -> float:
    """GFLOPs of one call; the CSR up-sampling (counted as a dense matmul by torch) is counted by its non-zeros."""
    from torch.utils.flop_counter import FlopCounterMode

    from train.model import inference
    from train.model.heads import MeshUpsampler

    # the counter sees no FLOPs inside the fused attention kernel on the CPU: count every attention
    # of the inference form on the two-products path, which computes the same products
    fused_from, inference.PRODUCT_ATTENTION_SCORES = inference.PRODUCT_ATTENTION_SCORES, float("inf")
    try:
        with torch.inference_mode(), FlopCounterMode(display=False, depth=16) as fc:
            inference.fast_inference(module)(*args)
    finally:
        inference.PRODUCT_ATTENTION_SCORES = fused_from
    counts = fc.get_flop_counts()
    total = fc.get_total_flops()
    batch = args[0].shape[0]
    for name, sub in module.named_modules():
        if isinstance(sub, MeshUpsampler):
            key = f"{type(module).__name__}.{name}"
            total -= sum(counts.get(key, {}).values())
            total += sum(2 * 3 * batch * getattr(sub, f"val_{lvl}").numel() for lvl in range(sub.num_steps))
    return total / 1e9


def frozen(module, args):
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return torch.jit.freeze(torch.jit.trace(module.eval(), args, check_trace=False))


def compiled(module, args):
    fn = torch.compile(module.eval(), dynamic=False)
    with torch.inference_mode():
        fn(*args)  # compile outside the timing
    return fn


def n_params(module) -> float:
    return sum(p.numel() for p in module.parameters()) / 1e6


def fresh_inputs(args, batch: int):
    """Random inputs like ``args`` with another batch size (the export's batch axis is dynamic)."""
    if args[0].ndim == 4:  # images
        return (torch.randn((batch,) + tuple(args[0].shape[1:])),)
    k = args[0].shape[1]
    return (torch.rand(batch, k, 2) * 1.6 - 0.8, torch.rand(batch, k))


def onnx_check(module, args, names_in, names_out, repeats, warmup, rounds=1):
    """Export, run with onnxruntime (1 thread), return (max |diff|, median ms) or a reason string."""
    try:
        import onnx  # noqa: F401
        import onnxruntime as ort
    except ImportError:
        return "onnx/onnxruntime not installed"
    import numpy as np

    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "model.onnx")
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                torch.onnx.export(module.eval(), args, path, input_names=names_in, output_names=names_out,
                                  dynamic_axes={n: {0: "batch"} for n in names_in}, opset_version=17,
                                  dynamo=False)
            except Exception as e:  # noqa: BLE001 - report, do not fail the benchmark
                return f"export failed: {type(e).__name__}: {str(e).splitlines()[0][:200]}"
        so = ort.SessionOptions()
        so.intra_op_num_threads = 1
        so.inter_op_num_threads = 1
        sess = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
        big = fresh_inputs(args, 3)
        feeds = {n: a.numpy() for n, a in zip(names_in, big)}
        got = sess.run(None, feeds)
        with torch.no_grad():
            ref = module(*big)
        diff = max(float(np.abs(g - r.numpy()).max()) for g, r in zip(got, ref))
        one = {n: a.numpy() for n, a in zip(names_in, args)}
        return diff, _timed(lambda: sess.run(None, one), repeats, warmup, rounds)


def _cpu_name() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def bodies(which: str):
    out = []
    if which in ("all", "smpl-sized"):
        out.append(("smpl-sized", synthetic_body_assets(6890)))
    if which in ("all", "open"):
        try:
            from smpl_layer import BodyModel

            out.append(("open", BodyAssets.from_body_model(BodyModel.load("open"))))
        except Exception as e:  # noqa: BLE001 - the open model may not be built yet
            print(f"# open body model unavailable ({type(e).__name__}: {e})", file=sys.stderr)
    return out


def ready_config(name: str = "keypoint_mocap"):
    """The model section of a ready config: ``keypoint_mocap`` (the keypoint branch the demo trains)
    or ``small_mixed`` (Ours-Small on the same keypoint side)."""
    try:
        from tools.cmd_train import resolve_config_path
        from train.config import load_config

        return load_config(resolve_config_path(name)).model
    except Exception as e:  # noqa: BLE001 - the benchmark still times the presets
        print(f"# {name} config unavailable ({type(e).__name__}: {e})", file=sys.stderr)
        return None


def bench_body(name, assets, args, rows):
    torch.manual_seed(0)

    def hierarchy(cfg):
        """The config's own vertex counts (``mesh_sizes``), or ``--factors`` when given."""
        if args.factors:
            hcfg = HierarchyConfig(factors=tuple(int(f) for f in args.factors.split(",")))
        else:
            hcfg = HierarchyConfig(counts=cfg.mesh_sizes) if cfg.mesh_sizes else None
        return build_mesh_hierarchy(assets.template_vertices, assets.faces, hcfg, cache_dir=args.cache_dir)

    def build(name_or_cfg):
        cfg = get_config(name_or_cfg) if isinstance(name_or_cfg, str) else name_or_cfg
        h = hierarchy(cfg)
        return XFormer(cfg, assets, h).eval(), f"{h.sizes[0]}->{'->'.join(str(n) for n in h.sizes[1:])}"

    s = args.image_size
    x = torch.randn(1, 3, s, s)
    kp = torch.rand(1, assets.num_keypoints, 2) * 1.6 - 0.8
    conf = torch.ones(1, assets.num_keypoints)
    (full, full_mesh), (kpo, kpo_mesh) = build("small"), build("keypoint-only")
    cases = [
        ("backbone (MobileNetV3-S)", full.backbone, (x,), full_mesh),
        ("small (full model)", XFormerInference(full), (x,), full_mesh),
        ("keypoint-only", KeypointInference(kpo), (kp, conf), kpo_mesh),
    ]
    ready = ready_config("small_mixed")
    if ready is not None:
        m, mesh = build(ready.xformer)
        cases.append(("small (small_mixed)", XFormerInference(m), (x,), mesh))
    ready = ready_config("keypoint_mocap")
    if ready is not None:
        m, mesh = build(ready.xformer)
        cases.append(("keypoint branch (keypoint_mocap)", KeypointInference(m), (kp, conf), mesh))
    if args.large:
        large, large_mesh = build("large")
        cases.append(("large (MobileNetV3-L)", XFormerInference(large), (x,), large_mesh))
    for label, module, inputs, tokens in cases:
        row = {"body": name, "mesh": tokens, "model": label, "params_M": round(n_params(module), 3),
               "gflops": round(flops(module, inputs), 3)}
        timing = (args.repeats, args.warmup, args.rounds)
        row["eager_ms"], row["eager_cpu_ms"] = time_ms(fast_inference(module), inputs, *timing)
        row["jit_frozen_ms"], row["jit_frozen_cpu_ms"] = time_ms(frozen(module, inputs), inputs, *timing)
        if args.compile:
            try:
                row["compile_ms"], row["compile_cpu_ms"] = time_ms(compiled(module, inputs), inputs, *timing)
            except Exception as e:  # noqa: BLE001
                row["compile_ms"] = f"failed: {type(e).__name__}"
        if args.onnx and label != cases[0][0]:
            names = (["images"], ["joints", "vertices", "camera", "keypoints"]) if inputs[0].ndim == 4 else \
                (["keypoints", "confidence"], ["joints", "vertices", "camera"])
            res = onnx_check(module, inputs, *names, *timing)
            if isinstance(res, str):
                row["onnx"] = res
            else:
                row["onnx_max_diff"] = float(f"{res[0]:.2e}")
                row["onnxruntime_ms"], row["onnxruntime_cpu_ms"] = res[1]
        rows.append(row)
        print_row(row)


COLUMNS = ["body", "mesh", "model", "params_M", "gflops", "eager_ms", "jit_frozen_ms", "compile_ms",
           "onnxruntime_ms", "onnx_max_diff"]


def print_header():
    print("| " + " | ".join(COLUMNS) + " |")
    print("|" + "---|" * len(COLUMNS))


def _cell(row, c):
    v = row.get(c, "-")
    lo = row.get(c.replace("_ms", "_cpu_ms")) if c.endswith("_ms") else None
    return f"{v} ({lo})" if lo is not None and not isinstance(v, str) else str(v)


def print_row(row):
    print("| " + " | ".join(_cell(row, c) for c in COLUMNS) + " |", flush=True)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--body", choices=["all", "smpl-sized", "open"], default="all")
    p.add_argument("--image-size", type=int, default=224)
    p.add_argument("--repeats", type=int, default=30)
    p.add_argument("--warmup", type=int, default=5)
    p.add_argument("--rounds", type=int, default=3, help="timed rounds of --repeats calls; the best round counts")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--large", action="store_true", help="also time the large configuration")
    p.add_argument("--compile", action="store_true", help="also time torch.compile (minutes to compile)")
    p.add_argument("--no-onnx", dest="onnx", action="store_false", help="skip the ONNX export check")
    p.add_argument("--factors", default="", help="mesh hierarchy reduction per level instead of each config's "
                   "vertex counts (e.g. 4,4: the ratio rule)")
    p.add_argument("--cache-dir", default=None, help="mesh hierarchy cache (default: the user cache dir)")
    p.add_argument("--json", default=None, help="write the rows to this file")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"# torch {torch.__version__}, {args.threads} thread(s), {_cpu_name()}, {os.cpu_count()} cores, "
          f"load average {load:.1f}; batch 1, {args.image_size}x{args.image_size}; "
          f"times: median wall ms (median CPU ms of the thread) over {args.repeats} runs, best of {args.rounds} rounds")
    print_header()
    rows = []
    for name, assets in bodies(args.body):
        bench_body(name, assets, args, rows)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
