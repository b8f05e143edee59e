"""Renderer throughput at the crop size: silhouettes/s and RGB renders/s (one process).

    python benchmarks/bench_render.py [--model open] [--size 224] [--num 64]

Bodies come from the body model (random pose and shape, upright and facing the camera,
fitted into the crop); each figure is the best of --rounds timed rounds after warm-up.
"""
import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from benchmarks.timing import best_rate  # noqa: E402


def bodies(model, n, size, seed=0):
    rng = np.random.default_rng(seed)
    pose = np.zeros((n, model.num_joints * 3), np.float32)
    pose[:, 3:] = rng.normal(0, 0.25, (n, model.num_joints * 3 - 3))
    pose[:, 0] = np.pi  # Rx(pi): upright, facing the camera (docs/conventions.md)
    betas = rng.normal(0, 1, (n, min(10, model.num_betas))).astype(np.float32)
    out = model(pose, betas)
    v = out.vertices - out.joints[:, :1]
    lo, hi = v[..., :2].min(1), v[..., :2].max(1)
    s = 0.8 * size / (hi - lo).max(1)
    t = size / (2 * s[:, None]) - 0.5 * (lo + hi)
    return v.astype(np.float32), np.c_[s, t].astype(np.float32)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="open")
    ap.add_argument("--size", type=int, default=224)
    ap.add_argument("--num", type=int, default=64)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    from smpl_layer import BodyModel
    from synth.render import crops as render
    from synth.render.gl_context import gl_info
    from synth.shards.masks import pack_masks
    model = BodyModel.load(args.model)
    v, cam = bodies(model, args.num, args.size)
    f = model.faces
    labels = model.weights.argmax(1)
    print(f"GL: {' | '.join(gl_info())}")
    print(f"model {model.name}: {model.num_vertices} vertices, {len(f)} faces; crop {args.size}; "
          f"{args.num} bodies; best of {args.rounds}")
    render.render_silhouettes(v[:2], f, cam[:2], args.size)  # warm-up (context, shaders)
    render.render_rgb(v[:2], f, cam[:2], args.size, np.arange(2), vertex_labels=labels)
    sil = best_rate(lambda: render.render_silhouettes(v, f, cam, args.size), args.num, args.rounds, min_time=0)
    packed = best_rate(lambda: pack_masks(render.render_silhouettes(v, f, cam, args.size)),
                       args.num, 1, min_time=0)
    rgb = best_rate(lambda: render.render_rgb(v, f, cam, args.size, np.arange(args.num),
                                              vertex_labels=labels), args.num, args.rounds, min_time=0)
    print(f"silhouettes/s {sil:8.1f}   (with packing {packed:.1f})")
    print(f"rgb renders/s {rgb:8.1f}")


if __name__ == "__main__":
    main()
