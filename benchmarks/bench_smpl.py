"""Body-layer throughput vs smplx, single-threaded: `python benchmarks/bench_smpl.py [--model PATH]`.

Prints bodies/s at batch 1, 64, 512 for the full mesh, joints only and the COCO
keypoint subset; smplx (torch CPU, one thread) on the same model in the same run;
FLOPs per body and the fraction of the measured single-core sgemm rate reached.
"""
import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"  # before numpy / torch are imported

import argparse  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from smpl_layer import BodyModel  # noqa: E402
from benchmarks.timing import best_rate as rate  # noqa: E402


def sgemm_rate(n=2048):
    a = np.random.default_rng(0).random((n, n), dtype=np.float32)
    return rate(lambda: a @ a, 1) * 2 * n ** 3


def flops_full(V, J, K):
    # blend GEMM (3V x K), skinning GEMM (V x J x 12), transform application (~21 per vertex)
    return 2 * 3 * V * K + 2 * V * J * 12 + 21 * V


def make_model(path):
    if path:
        return BodyModel.load(path), None
    from model_writers import random_model, write_npz
    arrays = random_model(num_vertices=6890, num_betas=10, seed=0)
    d = tempfile.mkdtemp()
    return BodyModel.load(write_npz(Path(d) / "SMPL_NEUTRAL.npz", arrays)), arrays


def smplx_runner(model, arrays, pose, betas):
    try:
        import smplx
        import torch
        from smplx.utils import Struct
    except ImportError:
        return None
    torch.set_num_threads(1)
    if arrays is None:
        d = model.data
        # smplx needs posedirs: zeros stand in for a model without pose correctives.
        posedirs = d.posedirs if d.posedirs is not None else np.zeros((len(d.v_template), 3, 207), np.float32)
        arrays = dict(v_template=d.v_template, shapedirs=d.shapedirs, posedirs=posedirs, J_regressor=d.J_regressor,
                      weights=d.weights, kintree_table=np.stack([d.parents, np.arange(len(d.parents))]), f=d.faces)
    layer = smplx.SMPL(model_path="", data_struct=Struct(**arrays), num_betas=betas.shape[1])
    go, bp, bt = (torch.from_numpy(x) for x in (pose[:, :3], pose[:, 3:], betas))

    def run():
        with torch.no_grad():
            layer(global_orient=go, body_pose=bp, betas=bt)
    return run


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--model", help="an SMPL file to benchmark (default: a random SMPL-sized model with posedirs)")
    ap.add_argument("--batches", default="1,64,512")
    args = ap.parse_args()
    model, arrays = make_model(args.model)
    if model.model_type != "smpl":
        sys.exit("bench_smpl: give an SMPL (24-joint) model")
    V, J, nb = model.num_vertices, model.num_joints, min(10, model.num_betas)
    P = 0 if model.posedirs is None else model.posedirs.shape[2]
    if "coco17" not in model.keypoint_sets:  # a regressor touching ~200 vertices, like real ones
        rng = np.random.default_rng(0)
        reg = np.zeros((17, V), np.float32)
        for k in range(17):
            reg[k, rng.choice(V, 12, replace=False)] = 1 / 12
        model.add_keypoint_set("coco17", reg, [f"k{i}" for i in range(17)])
    n_sub = int(np.count_nonzero(np.any(model.keypoint_set("coco17").regressor != 0, axis=0)))
    peak = sgemm_rate()
    f_full = flops_full(V, J, 1 + P + nb)
    f_sub = flops_full(n_sub, J, 1 + P + nb) + 2 * 17 * n_sub * 3
    print(f"model: V={V} J={J} posedirs={P} betas={nb}; keypoint subset {n_sub} vertices")
    print(f"single-core sgemm (2048^3, float32): {peak / 1e9:.1f} GFLOP/s; FLOPs/body full {f_full / 1e6:.2f} M, "
          f"subset {f_sub / 1e6:.3f} M")
    hdr = f"{'path':<10} {'batch':>5} {'ours bodies/s':>14} {'smplx bodies/s':>15} {'ratio':>7} {'GFLOP/s':>8} {'% peak':>7}"
    print(hdr)
    print("-" * len(hdr))
    rng = np.random.default_rng(1)
    for B in [int(b) for b in args.batches.split(",")]:
        pose = rng.normal(0, 0.4, (B, 3 * J)).astype(np.float32)
        betas = rng.normal(0, 1, (B, nb)).astype(np.float32)
        ref = smplx_runner(model, arrays, pose, betas)
        ref_rate = rate(ref, B) if ref else float("nan")
        rows = [
            ("full", rate(lambda: model(pose, betas), B), f_full),
            ("joints", rate(lambda: model(pose, betas, return_vertices=False), B), None),
            ("coco17", rate(lambda: model.keypoints(pose, betas, keypoint_set="coco17"), B), f_sub),
        ]
        for name, r, f in rows:
            g = f"{r * f / 1e9:8.1f} {100 * r * f / peak:6.1f}%" if f else f"{'-':>8} {'-':>7}"
            print(f"{name:<10} {B:>5} {r:>14,.0f} {ref_rate:>15,.0f} {r / ref_rate:>6.1f}x {g}")
    print("smplx column: smplx.SMPL full forward (vertices + joints), torch CPU, 1 thread, no_grad.")
    if P == 0:
        print("this model has no pose correctives: smplx is given zero posedirs and still multiplies them.")


if __name__ == "__main__":
    main()
