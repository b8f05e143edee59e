"""Lifting ablations on a CPU-second budget: one network (any ``keypoint-only`` overrides, or the
MLP lifter) trained in-process on shards held in memory, for a budget of **process CPU seconds**
(robust to other jobs on a shared machine, unlike wall time), then evaluated on held-out shards.

    python benchmarks/bench_lifting_cpu.py --train DIR --val DIR --cpu 100 --threads 1 \\
        --overrides '{"mesh_sizes": [216, 54], "d_model": 64}' --weights '{"vertex_levels": [0, 1, 1]}'
    python benchmarks/bench_lifting_cpu.py --train DIR --val DIR --config mlp-lifter --bs 256 --lr 3e-3

The same network, loss and metric code as ``xformer train`` / ``xformer eval``; the loop is a
plain one (uniform batches, flip p = 0.5, linear warm-up then cosine over the budget, grad clip
1) so that many variants can be compared quickly.  Prints one JSON line.
"""
import argparse
import glob
import json
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from train.config import config_from_dict  # noqa: E402
from train.data.sample import pixels_to_normalized  # noqa: E402
from train.evaluation.metrics import mpjpe, pa_mpjpe  # noqa: E402
from train.tasks.spec import build_task, spec_from_config  # noqa: E402


def load(path, vertex_index=None, mirror=None):
    """Shard arrays as tensors: input / target 2D (normalised), joints, and the vertices ``vertex_index``
    (``v``) and their mirror images ``mirror[vertex_index]`` (``vm``, for flipped samples)."""
    out = {k: [] for k in ("kp", "tgt", "j3", "v", "vm")}
    for f in sorted(glob.glob(str(Path(path) / "shard-*.h5"))):
        with h5py.File(f, "r") as h:
            w = float(h.attrs["crop_size"])
            raw = h["keypoints_2d"][:].astype(np.float32)
            vis = (raw[..., 2:3] > 0).astype(np.float32)
            out["kp"].append(np.concatenate([pixels_to_normalized(raw[..., :2], w) * vis, raw[..., 2:3] * vis], -1))
            out["tgt"].append(pixels_to_normalized(h["keypoints_2d_target"][:], w))
            out["j3"].append(h["joints_3d"][:].astype(np.float32))
            if vertex_index is not None:
                v = h["vertices"]
                for a in range(0, v.shape[0], 256):
                    block = v[a:a + 256]
                    out["v"].append(block[:, vertex_index].astype(np.float32))
                    out["vm"].append(block[:, mirror[vertex_index]].astype(np.float32))
    return {k: torch.from_numpy(np.concatenate(v)) for k, v in out.items() if v}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--train", required=True)
    ap.add_argument("--val", required=True)
    ap.add_argument("--config", default="keypoint-only", help="keypoint-only (with --overrides) or mlp-lifter")
    ap.add_argument("--overrides", default="{}", help="JSON: XFormerConfig (or LifterConfig) fields")
    ap.add_argument("--weights", default="{}", help="JSON: loss weights")
    ap.add_argument("--bs", type=int, default=128)
    ap.add_argument("--lr", type=float, default=3e-3)
    ap.add_argument("--cpu", type=float, default=100, help="budget: process CPU seconds of training")
    ap.add_argument("--steps", type=int, default=0, help="budget: steps instead (equal-sample comparisons)")
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    fields = "lifter" if a.config == "mlp-lifter" else "xformer"
    cfg = config_from_dict({"model": {"name": a.config, fields: json.loads(a.overrides)},
                            "loss": {"weights": json.loads(a.weights)}})
    task = build_task(spec_from_config(cfg))
    fm = task.flip_maps
    tr, va = load(a.train, task.vertex_index, fm.vertices), load(a.val)
    m = task.model
    opt = torch.optim.Adam(m.parameters(), lr=a.lr)
    kperm, jperm = torch.tensor(fm.keypoints), torch.tensor(fm.joints)
    n = tr["kp"].shape[0]
    g = torch.Generator().manual_seed(0)
    t0c, t0w, step = time.process_time(), time.time(), 0
    while True:
        used = time.process_time() - t0c
        if (a.steps and step >= a.steps) or (not a.steps and used >= a.cpu):
            break
        frac = min(1.0, step / a.steps if a.steps else used / a.cpu)
        for pg in opt.param_groups:
            pg["lr"] = a.lr * min(1.0, (step + 1) / 50) * (0.05 + 0.95 * 0.5 * (1 + np.cos(np.pi * frac)))
        idx = torch.randint(0, n, (a.bs,), generator=g)
        b = {"keypoints_2d": tr["kp"][idx], "keypoints_2d_target": tr["tgt"][idx], "joints_3d": tr["j3"][idx]}
        f = torch.rand(a.bs, generator=g) < 0.5
        if "v" in tr:  # flipped samples: the mirror image of each vertex the loss reads
            b["vertices"] = torch.where(f[:, None, None], tr["vm"][idx] * torch.tensor([-1.0, 1, 1]), tr["v"][idx])
        for k, p in (("keypoints_2d", kperm), ("keypoints_2d_target", kperm), ("joints_3d", jperm)):
            if f.any():
                x = b[k][f][:, p]
                x[..., 0] = -x[..., 0]
                b[k][f] = x
        ones = torch.ones(a.bs)
        b.update(has_image=torch.zeros(a.bs), has_2d=ones, has_3d=ones, has_vertices=ones * ("v" in tr),
                 keypoint_visibility=torch.ones(a.bs, b["keypoints_2d"].shape[1]))
        m.train()
        loss, _ = task.loss(task.forward(m, b), b)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(m.parameters(), 1.0)
        opt.step()
        step += 1
    cpu, wall = time.process_time() - t0c, time.time() - t0w
    m.eval()
    with torch.no_grad():  # clean 2D input
        kp = torch.cat([va["tgt"], torch.ones(va["tgt"].shape[0], va["tgt"].shape[1], 1)], -1)
        b = {"keypoints_2d": kp, "has_image": torch.zeros(kp.shape[0])}
        pj = task.predictions(task.forward(m, b))["kp"]["joints"]
        res = dict(mpjpe=round(float(mpjpe(pj, va["j3"])), 1), pa_mpjpe=round(float(pa_mpjpe(pj, va["j3"])), 1))
    print(json.dumps(dict(config=a.config, overrides=json.loads(a.overrides), weights=json.loads(a.weights),
                          bs=a.bs, lr=a.lr, params=sum(p.numel() for p in m.parameters()), steps=step,
                          samples=step * a.bs, cpu_s=round(cpu, 1), wall_s=round(wall, 1),
                          samples_per_cpu_s=round(step * a.bs / max(cpu, 1e-9)), **res)), flush=True)


if __name__ == "__main__":
    main()
