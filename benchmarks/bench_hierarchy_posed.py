"""Mesh-hierarchy up-sampling on posed bodies: exact coarse meshes (selection) up-sampled back.

    python benchmarks/bench_hierarchy_posed.py

50 poses from the held-out clips of the shipped CMU motion set on the open body (betas 0, centred on
their mean); vertex error mean / p99 / max (mm) per level, for the hierarchy fitted on the template
alone (geodesic candidates, convex, 4 non-zeros) and for the part-wise one the tasks build
(``body_hierarchy_config``, the body's skinning weights and 32 training-clip poses), with the
template round trip and the build time beside them.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def main():
    from smpl_layer import BodyModel
    from train.model.mesh_hierarchy import HierarchyConfig, body_hierarchy_config, compute_mesh_hierarchy
    from train.tasks.task_assets import hierarchy_bodies, shipped_motion_set, split_frames

    body = BodyModel.load("open")
    ms = shipped_motion_set()
    rows = np.random.default_rng(0).choice(split_frames(ms, "val"), 50, replace=False)
    v = body(ms.pose[rows].astype(np.float32)).vertices.astype(np.float64)
    v -= v.mean(1, keepdims=True)
    t = np.asarray(body.v_template, np.float64)
    print(f"{'hierarchy':34s}{'from':>6s}{'mean':>7s}{'p99':>7s}{'max':>7s}{'tmpl mean':>10s}{'tmpl max':>9s}"
          f"{'build s':>8s}")
    for counts, lvls in (((1723, 431), (2,)), ((216, 54), (1, 2))):
        for name, cfg, skin, posed in (("template-fitted (before)", HierarchyConfig(counts=counts), None, None),
                                       ("part-wise, posed (body_hierarchy)", body_hierarchy_config(counts),
                                        body.weights, hierarchy_bodies(body))):
            t0 = time.perf_counter()
            h = compute_mesh_hierarchy(body.v_template, body.faces, cfg, skin, posed)
            dt = time.perf_counter() - t0
            for lvl in lvls:
                e = np.linalg.norm(h.upsample(h.downsample(v, lvl), lvl) - v, axis=-1) * 1000
                et = np.linalg.norm(h.upsample(h.downsample(t, lvl), lvl) - t, axis=-1) * 1000
                print(f"{name:34s}{h.sizes[lvl]:6d}{e.mean():7.1f}{np.percentile(e, 99):7.1f}{e.max():7.1f}"
                      f"{et.mean():10.1f}{et.max():9.1f}{dt:8.1f}", flush=True)


if __name__ == "__main__":
    main()
