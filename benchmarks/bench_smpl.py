"""Body-layer throughput vs smplx and vs the machine's limits, single-threaded:
`python benchmarks/bench_smpl.py [--model PATH|open] [--batches 1,64,512]`.

Prints bodies/s at each batch for the full mesh, joints only and the COCO keypoint
subset, next to, all measured in the same run: smplx (torch CPU, one thread) on the
same model, the layer's plain reference implementation without its speed-ups
(tests/reference_layer.py), and the limit the path is held to. Batch > 1: the compute limit, the single-core sgemm rate
divided by the layer's FLOPs per body. Batch 1, full mesh: the memory limit, the bare
pose-corrective product ``feature (1, P) @ posedirs (P, 3V)`` (it reads the whole
matrix once per body; for a model without pose correctives, the shape-blend product
the layer cannot avoid). Below that row, the rate of the call's blend and transform
products alone, on the operands the layer keeps: the most a call can reach while its
products keep the shapes that keep its bits.
"""
import single_thread  # noqa: F401 - first: one BLAS thread before numpy / torch are imported

# isort: split

import argparse  # noqa: E402
import os  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from reference_layer import ReferenceLayer  # noqa: E402

from benchmarks.timing import best_rates  # noqa: E402
from smpl_layer import BodyModel  # noqa: E402

TIMING = {"rounds": 5}


SGEMM_N = 2048


def sgemm_call():
    """One 2048^3 float32 product (2 * 2048^3 FLOPs): the core's compute rate."""
    a = np.random.default_rng(0).random((SGEMM_N, SGEMM_N), dtype=np.float32)
    return lambda: a @ a


def matvec_call(model, P, nb):
    """One bare (1, P) @ (P, 3V) product on the model's own blend rows (P pose correctives, or
    the nb shape directions and the template when it has none): reading them is the batch-1 limit."""
    M = model._full.M
    rows = np.ascontiguousarray(M[1:1 + P] if P else M[:1 + nb])
    f = np.random.default_rng(0).normal(0, 0.1, (1, rows.shape[0])).astype(np.float32)
    return lambda: f @ rows


def products_call(model, K):
    """The two products of a batch-1 full-mesh call with their operands, nothing else: the blend
    (1, K) @ (K, 3V) and the transforms (12, J) @ (J, V). No implementation that computes these
    two (the shapes the layer keeps so that its bits never change) runs faster than this."""
    M, Wt = model._full.M[:K], model._full.Wt
    rng = np.random.default_rng(0)
    coef = rng.normal(0, 0.1, (1, K)).astype(np.float32)
    A = rng.normal(0, 0.5, (12, Wt.shape[0])).astype(np.float32)
    return lambda: (np.matmul(coef, M), np.matmul(A, Wt))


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
    ap.add_argument("--rounds", type=int, default=TIMING["rounds"],
                    help="best of this many timing rounds (more on a busy machine)")
    args = ap.parse_args()
    TIMING["rounds"] = args.rounds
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
    sgemm, matvec, products = sgemm_call(), matvec_call(model, P, nb), products_call(model, 1 + P + nb)
    sgemm_flops = 2 * SGEMM_N ** 3
    reference = ReferenceLayer(model)
    f_full = flops_full(V, J, 1 + P + nb)
    f_sub = flops_full(n_sub, J, 1 + P + nb) + 2 * 17 * n_sub * 3
    print(f"model: V={V} J={J} posedirs={P} betas={nb}; keypoint subset {n_sub} vertices; "
          f"load average at start {os.getloadavg()[0]:.2f}")
    print(f"compute limit (batch > 1): single-core sgemm ({SGEMM_N}^3, float32) rate over the layer's FLOPs/body: "
          f"full mesh {f_full / 1e6:.2f} M, subset {f_sub / 1e6:.3f} M")
    what = f"feature (1, {P}) @ posedirs ({P}, {3 * V})" if P else f"shape blend (1, {1 + nb}) @ ({1 + nb}, {3 * V})"
    print(f"memory limit (batch 1, full mesh): bare {what}, float32, products/s")
    print("each row times the layer, its reference implementation, smplx and the limit in interleaved rounds")
    hdr = (f"{'path':<7} {'batch':>5} {'bodies/s':>10} {'reference':>9} {'smplx':>7} {'x smplx':>8} "
           f"{'limit':>8} {'% limit':>8} {'GFLOP/s':>8} {'us/call saved':>13}")
    print(hdr)
    print("-" * len(hdr))
    rng = np.random.default_rng(1)
    for B in [int(b) for b in args.batches.split(",")]:
        pose = rng.normal(0, 0.4, (B, 3 * J)).astype(np.float32)
        betas = rng.normal(0, 1, (B, nb)).astype(np.float32)
        smplx_call = smplx_runner(model, arrays, pose, betas) or (lambda: None)
        smplx_rate = None
        rows = [
            ("full", lambda: model(pose, betas), lambda: reference(pose, betas),
             (matvec, 1.0) if B == 1 else (sgemm, sgemm_flops / f_full)),
            ("joints", lambda: model(pose, betas, return_vertices=False),
             lambda: reference(pose, betas, return_vertices=False), None),
            ("coco17", lambda: model.keypoints(pose, betas, keypoint_set="coco17"),
             lambda: reference.keypoints(pose, betas, keypoint_set="coco17"),
             None if B == 1 else (sgemm, sgemm_flops / f_sub)),
        ]
        for name, ours, before, limit in rows:
            with_floor = B == 1 and name == "full"
            fns = [ours, before] + ([smplx_call] if smplx_rate is None else []) + ([limit[0]] if limit else [])
            calls = best_rates(fns + ([products] if with_floor else []), 1, rounds=TIMING["rounds"])
            floor = calls.pop() if with_floor else None
            r, r0 = calls[0] * B, calls[1] * B
            if smplx_rate is None:  # smplx always computes the full mesh: timed once per batch
                smplx_rate = calls[2] * B
            lim = f"{'-':>8} {'-':>8} {'-':>8}"
            if limit:
                cap = calls[-1] * limit[1]
                flops = f_full if name == "full" else f_sub
                lim = f"{cap:>8,.0f} {100 * r / cap:>7.1f}% {r * flops / 1e9:>8.1f}"
            saved = 1e6 * B * (1 / r0 - 1 / r)
            print(f"{name:<7} {B:>5} {r:>10,.0f} {r0:>9,.0f} {smplx_rate:>7,.0f} {r / smplx_rate:>7.1f}x {lim} "
                  f"{saved:>13.1f}")
            if with_floor:
                print(f"{'':<7} {'':>5} {floor:>10,.0f}  <- the call's blend and transform products alone: "
                      f"{100 * floor / cap:.1f}% of the limit, the layer at {100 * r / floor:.1f}% of them")
    print("smplx: smplx.SMPL full forward (vertices + joints), torch CPU, 1 thread, no_grad; reference: the plain "
          "reference layer, same path; us/call saved: reference minus ours, per call of the batch.")
    print(f"load average at end {os.getloadavg()[0]:.2f}")
    if P == 0:
        print("this model has no pose correctives: smplx is given zero posedirs and still multiplies them.")


if __name__ == "__main__":
    main()
