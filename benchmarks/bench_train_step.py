"""CPU time of one training step of the XFormer network: forward + backward of a mixed batch.

    python benchmarks/bench_train_step.py                      # small_mixed, batch 32 (16 with images), 2 threads
    python benchmarks/bench_train_step.py --batch 64 --images 64 --threads 1 --rounds 5

The network is the ``small_mixed`` configuration (Ours-Small as the project trains it, open
body model) in training mode, its batch ``--batch`` samples of which ``--images`` carry a
224x224 image (the rest are MoCap samples: keypoints only).  The loss is a stand-in (the
mean square of every output the real losses read: joints, each branch's coarse and middle
meshes, heatmaps, offsets), so the backward pass reaches the same parameters; the data
pipeline and the optimiser step are not timed.  The same network (the same weights) is
timed with its backbone and keypoint decoder channels-last, maps and weights (the project's
layout), and in torch's default layout, in interleaved rounds, best of ``--rounds``.
"""
from __future__ import annotations

import argparse
import copy
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def build(config: str):
    from smpl_layer import BodyModel
    from tools.cmd_train import resolve_config_path
    from train.config import load_config
    from train.model import BodyAssets, XFormer
    from train.tasks.task_assets import body_hierarchy

    cfg = load_config(resolve_config_path(config)).model.xformer
    if not cfg.use_image:
        raise SystemExit(f"{config} has no image branch; this benchmark times image batches")
    body = BodyModel.load("open")
    assets = BodyAssets.from_body_model(body)
    hier = body_hierarchy(body, assets, cfg.mesh_sizes)  # the tasks' own (part-wise) up-sampling
    return XFormer(cfg, assets, hier).train()


def step(model, images, keypoints, has_image) -> None:
    out = model(images, keypoints, has_image=has_image, full_mesh=False)
    parts = [out.joints, out.kp.vertices[1], out.kp.vertices[2]]
    if out.img is not None:
        parts += [out.img.vertices[1], out.img.vertices[2], out.heatmaps, out.offsets]
    sum(p.square().mean() for p in parts).backward()


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default="small_mixed")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--images", type=int, default=16, help="samples of the batch with an image")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=3, help="timed steps per round")
    args = ap.parse_args(argv)
    if not 0 < args.images <= args.batch:
        raise SystemExit("--images must be between 1 and --batch")

    import torch

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    project = build(args.config)
    nchw = copy.deepcopy(project)  # the same weights, backbone and decoder in torch's default layout
    nchw.backbone.channels_last = False
    nchw.backbone.to(memory_format=torch.contiguous_format)
    nchw.keypoint_decoder.to(memory_format=torch.contiguous_format)
    images = torch.randn(args.images, 3, 224, 224)
    keypoints = torch.rand(args.batch, project.num_keypoints, 2) * 1.6 - 0.8
    has_image = torch.zeros(args.batch, dtype=torch.bool)
    has_image[: args.images] = True
    layouts = {"channels-last (project)": project, "default NCHW (comparison)": nchw}
    best = {name: float("inf") for name in layouts}
    for r in range(args.rounds + 1):  # the first round warms up
        for name, model in layouts.items():
            t0 = time.perf_counter()
            for _ in range(args.steps):
                model.zero_grad(set_to_none=True)
                step(model, images, keypoints, has_image)
            dt = (time.perf_counter() - t0) / args.steps
            if r > 0:
                best[name] = min(best[name], dt)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"# torch {torch.__version__}, {args.threads} thread(s), {args.config}, batch {args.batch} "
          f"({args.images} with images, 224x224), best of {args.rounds} rounds of {args.steps} steps, "
          f"load average {load:.1f}")
    print("| backbone layout | ms / step | samples / s |")
    print("|---|---|---|")
    for name, dt in best.items():
        print(f"| {name} | {1000 * dt:.0f} | {args.batch / dt:.0f} |")
    ref = best["default NCHW (comparison)"]
    print(f"channels-last steps take {best['channels-last (project)'] / ref:.2f}x the time of NCHW ones")


if __name__ == "__main__":
    main()
