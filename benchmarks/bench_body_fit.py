"""The body-model output against the truth: fit variants on held-out shards, from the network's exact-2D outputs.

    xformer generate --source cmu --split val --out /tmp/val --num-samples 1000 --seed 11 --workers 1 --quiet \
        jitter.shift_px=0 jitter.scale=[1,1]
    python benchmarks/bench_body_fit.py /tmp/val                      # the shipped default checkpoint

Runs the checkpoint's keypoint branch on the shards' clean 2D (as ``xformer eval --clean-input``),
then prints, per output: PVE (mean, p99 and max of the vertex error, mm, each mesh centred on
its regressed pelvis), PA-PVE, MPJPE, PA-MPJPE, faces turned > 90 deg against the true surface,
the 99th percentile of |log edge-length ratio| over all edges, and the fit's time per body
(batch of all samples, one thread).  Rows: the network's up-sampled mesh and its coarse levels,
then :func:`smpl_layer.body_fit.fit_body` variants (``--variants`` adds more: Python dict
literals of ``FitConfig`` fields plus ``level``, ``twist`` and ``twist_quantiles`` / ``twist_margin``,
the motion set's twist range they limit to).  ``--breakdown`` adds, for SMPL-24
bodies, where the turned faces and stretched edges of the network's mesh and of the default fit lie
(body parts by largest skinning weight) and, from the shards' true pose and betas, what causes
them: the default fit with the true betas, the true pose, the true local rotations of one part,
the true twist of the hands.
"""
from __future__ import annotations

import argparse
import ast
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

#: label -> FitConfig fields (+ level: 1 = 216 vertices, 2 = 54 in keypoint_mocap); "twist" = the motion set's limits
VARIANTS = {
    "naive: 1 pass, weak priors, L1": dict(level=1, iterations=1, beta_prior=1e-4, joint_weight=1.0, parent_prior=1e-4),
    "+ blend correction (2 passes), L1": dict(level=1, beta_prior=1e-4, joint_weight=1.0, parent_prior=1e-4),
    "+ joints x30, priors 1e-2, L1": dict(level=1, parent_prior=1e-2),
    "+ twist limits, L1": dict(level=1, parent_prior=1e-2, twist=True),
    "same on L2 (54 tokens)": dict(level=2, parent_prior=1e-2, twist=True),
    "default (L2, parent prior 3e-3)": dict(level=2, twist=True),
}


def network_outputs(task, shards: str):
    """Network joints, coarse levels and full mesh, true joints and vertices on the shards' clean 2D."""
    import torch

    from train.data.build import build_source
    from train.data.config import DataConfig, SourceConfig
    from train.data.integrity import DataChecks
    from train.data.mixing import MixedDataset
    from train.engine.trainer import make_eval_loader

    src = build_source("heldout", SourceConfig(path=shards, kind="mocap", clean_input=True), DataConfig(), task,
                       "val", DataChecks(False, "auto"))
    acc = {k: [] for k in ("joints", "levels", "full", "gt_j", "gt_v")}
    task.model.eval()
    with torch.no_grad():
        for b in make_eval_loader(MixedDataset([src], ["heldout"]), 250, 0):
            out = task.forward(task.model, b)
            acc["joints"].append(out.joints.numpy())
            acc["levels"].append([v.numpy() for v in out.kp.vertices[1:]])
            acc["full"].append(out.vertices.numpy())
            acc["gt_j"].append(b["joints_3d"].numpy())
            acc["gt_v"].append(b["vertices"].float().numpy())
    levels = [np.concatenate([lv[i] for lv in acc["levels"]]) for i in range(len(acc["levels"][0]))]
    return {k: np.concatenate(v) for k, v in acc.items() if k != "levels"}, levels


def surface_row(label, v, j, gt_v, gt_j, root_row, faces, edges, dt=None):
    import torch

    from train.evaluation.metrics import edge_log_ratio, faces_turned, procrustes_align

    def centre(x):
        return x - np.einsum("v,bvc->bc", root_row, x.astype(np.float64))[:, None].astype(np.float32)

    v, g = centre(v), centre(gt_v)
    e = np.linalg.norm(v - g, axis=-1) * 1000
    pa = procrustes_align(torch.from_numpy(v).double(), torch.from_numpy(g).double()).numpy()
    pj = procrustes_align(torch.from_numpy(j).double(), torch.from_numpy(gt_j).double()).numpy()
    turned = faces_turned(torch.from_numpy(v), torch.from_numpy(g), faces).item()
    ratio = edge_log_ratio(torch.from_numpy(v), torch.from_numpy(g), edges).numpy()
    mp = (np.linalg.norm((j - j[:, :1]) - (gt_j - gt_j[:, :1]), axis=-1) * 1000).mean()
    print(f"{label:36s}{e.mean():7.1f}{np.percentile(e, 99):7.0f}{e.max():7.0f}"
          f"{(np.linalg.norm(pa - g, axis=-1) * 1000).mean():8.1f}{mp:7.1f}"
          f"{(np.linalg.norm(pj - gt_j, axis=-1) * 1000).mean():7.1f}{turned:8.2f}{np.percentile(ratio, 99):8.3f}"
          + (f"{dt * 1e3:8.2f}" if dt is not None else ""), flush=True)


#: body parts of SMPL-24 joints for --breakdown
PARTS = {"hands": [20, 21, 22, 23], "forearms": [18, 19], "upper arms": [16, 17], "feet": [7, 8, 10, 11],
         "shins": [4, 5], "thighs": [1, 2], "torso": [0, 3, 6, 9, 13, 14], "head, neck": [12, 15]}


def shard_params(shards: str, gt_v: np.ndarray):
    """The shards' true pose (B, 72) and betas (B, S) in the loader's order (checked on the vertices), or None."""
    import h5py

    pose, betas, verts = [], [], []
    for f in sorted(Path(shards).glob("*.h5")):
        with h5py.File(f, "r") as h:
            if "pose" not in h or "betas" not in h:
                return None
            pose.append(h["pose"][:]), betas.append(h["betas"][:]), verts.append(h["vertices"][:, :8])
    verts = np.concatenate(verts).astype(np.float32) if verts else np.zeros((0, 8, 3), np.float32)
    if verts.shape[0] != gt_v.shape[0] or not np.array_equal(verts, gt_v[:, :8]):
        return None
    return np.concatenate(pose), np.concatenate(betas)


def part_table(label, v, gt_v, root_row, faces, edges, weights, max_log_ratio=0.35):
    """Per body part: its share of the faces, of the turned faces, turned % within it; its share of the
    edges, of the edges with |log length ratio| > max_log_ratio, and its edges' 99th percentile."""
    import torch

    from train.evaluation.metrics import edge_log_ratio, face_normals

    def centre(x):
        return x - np.einsum("v,bvc->bc", root_row, x.astype(np.float64))[:, None].astype(np.float32)

    v, g = torch.from_numpy(centre(v)), torch.from_numpy(centre(gt_v))
    turned = []
    for s in range(0, len(v), 64):
        n_p, n_g = face_normals(v[s:s + 64], faces), face_normals(g[s:s + 64], faces)
        turned.append((((n_p * n_g).sum(-1) < 0) & (torch.linalg.norm(n_g, dim=-1) > 1e-12)).numpy())
    turned = np.concatenate(turned)
    ratio = edge_log_ratio(v, g, edges).numpy()
    big = ratio > max_log_ratio
    f_part = weights[faces.numpy()].sum(1).argmax(1)
    e_part = weights[edges.numpy()].sum(1).argmax(1)
    print(f"  {label}: {turned.mean() * 100:.2f} % faces turned, {big.mean() * 100:.2f} % edges > {max_log_ratio}")
    print(f"  {'part':12s}{'faces%':>8s}{'of turned%':>11s}{'turned%':>9s}{'edges%':>8s}{'of >.35%':>9s}{'edge99':>8s}")
    for name, js in PARTS.items():
        fm, em = np.isin(f_part, js), np.isin(e_part, js)
        of_turned = turned[:, fm].sum() / max(turned.sum(), 1) * 100
        of_big = big[:, em].sum() / max(big.sum(), 1) * 100
        print(f"  {name:12s}{fm.mean() * 100:8.1f}{of_turned:11.1f}{turned[:, fm].mean() * 100:9.2f}"
              f"{em.mean() * 100:8.1f}{of_big:9.1f}{np.percentile(ratio[:, em], 99):8.3f}", flush=True)


def breakdown(body, z, pose, betas, truth, root_row, faces, edges):
    """--breakdown: the part tables, then rows of the default fit with parts of the truth put in."""
    from smpl_layer.body_fit import bone_axes, twist_from_axis_angle
    from smpl_layer.rotations import axis_angle_to_matrix, matrix_to_axis_angle

    weights = np.asarray(body.weights, np.float64)
    print("where the errors lie (parts by largest skinning weight)")
    part_table("network: up-sampled mesh", z["full"], z["gt_v"], root_row, faces, edges, weights)
    fitted = body(pose.astype(np.float32), betas.astype(np.float32))
    part_table("default fit", fitted.vertices, z["gt_v"], root_row, faces, edges, weights)
    if truth is None:
        print("(the shards hold no pose and betas in the loader's order: no causes)")
        return
    t_pose, t_betas = truth[0].astype(np.float64), truth[1][:, :betas.shape[1]].astype(np.float64)
    print("what causes them: the default fit with part of the truth put in")
    J = body.num_joints
    fp, tp = pose.reshape(-1, J, 3), t_pose.reshape(-1, J, 3)
    rows = {"with the true betas": (pose, t_betas), "the true pose, the fit's betas": (t_pose, betas)}
    for name, js in PARTS.items():
        p = fp.copy()
        p[:, js] = tp[:, js]
        rows[f"true local rotations: {name}"] = (p.reshape(len(p), -1), betas)
    jt = np.asarray(body.J_regressor, np.float64) @ np.asarray(body.v_template, np.float64)
    axes = bone_axes(jt, np.asarray(body.parents))
    js = np.array(PARTS["hands"])
    d = (twist_from_axis_angle(tp, axes) - twist_from_axis_angle(fp, axes))[:, js]
    R = axis_angle_to_matrix(fp[:, js]) @ axis_angle_to_matrix(d[..., None] * axes[js])
    p = fp.copy()
    p[:, js] = matrix_to_axis_angle(R)
    rows["true twist (fit's swing): hands"] = (p.reshape(len(p), -1), betas)
    R = axis_angle_to_matrix(tp[:, js]) @ axis_angle_to_matrix(-d[..., None] * axes[js])
    p = fp.copy()
    p[:, js] = matrix_to_axis_angle(R)
    rows["true swing (fit's twist): hands"] = (p.reshape(len(p), -1), betas)
    for label, (p, b) in rows.items():
        out = body(p.astype(np.float32), b.astype(np.float32))
        surface_row(label[:35], out.vertices, out.joints, z["gt_v"], z["gt_j"], root_row, faces, edges)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("shards", help="a folder of held-out shards (xformer generate --split val)")
    ap.add_argument("--checkpoint", help="default: the shipped default checkpoint")
    ap.add_argument("--render", help="write a PNG here: the truth, the network's mesh and the default fit "
                                     "(rows) of --render-samples, front and side views")
    ap.add_argument("--render-samples", default="0,137,402,650")
    ap.add_argument("--breakdown", action="store_true",
                    help="also where the default fit's turned faces and stretched edges lie, and their causes")
    ap.add_argument("--variants", nargs="*", default=[],
                    help="more fit variants as dict literals, e.g. \"{'level': 2, 'iterations': 3, 'twist': True}\"")
    a = ap.parse_args(argv)
    import os

    import torch

    from smpl_layer.body_fit import FitConfig, FitPlan, fit_body
    from train.evaluation.metrics import mesh_edges
    from train.predict.body_params import coarse_root_weights, motion_twist_limits
    from train.tasks.weights import load_task

    torch.set_num_threads(1)
    loaded = load_task(a.checkpoint)
    task = loaded.task
    body, h = task.body, task.hierarchy
    z, levels = network_outputs(task, a.shards)
    root_row = np.asarray(body.J_regressor[task.root_index], np.float64)
    faces = torch.as_tensor(np.asarray(body.faces, np.int64))
    edges = mesh_edges(faces)
    print(f"{len(z['joints'])} samples of {a.shards}, {loaded.path}, load average {os.getloadavg()[0]:.1f}")
    print(f"{'':36s}{'PVE':>7s}{'p99':>7s}{'max':>7s}{'PA-PVE':>8s}{'MPJPE':>7s}{'PA-MPJ':>7s}{'turned%':>8s}"
          f"{'edge99':>8s}{'ms/body':>8s}")
    surface_row("network: up-sampled mesh", z["full"], z["joints"], z["gt_v"], z["gt_j"], root_row, faces, edges)
    targets = {}
    for lvl, coarse in enumerate(levels, start=1):
        w = coarse_root_weights(h, root_row, lvl)
        c = coarse - np.einsum("v,bvc->bc", w, coarse.astype(np.float64))[:, None].astype(np.float32)
        g = z["gt_v"][:, h.select_full[lvl]]
        g = g - np.einsum("v,bvc->bc", root_row, z["gt_v"].astype(np.float64))[:, None].astype(np.float32)
        print(f"network: level {lvl} ({c.shape[1]} vertices) PVE {np.linalg.norm(c - g, axis=-1).mean() * 1000:.1f}")
        targets[lvl] = c
    joints = z["joints"] - z["joints"][:, :1]
    twist = tuple(map(tuple, motion_twist_limits(body).tolist()))
    variants = dict(VARIANTS)
    default_fit = None
    for text in a.variants:
        variants[text] = ast.literal_eval(text)
    for label, kw in variants.items():
        kw = dict(kw)
        lvl = kw.pop("level", 2)
        if kw.pop("twist", False):
            kw["twist_limits"] = twist
        if "twist_quantiles" in kw or "twist_margin" in kw:  # limits from other quantiles of the motion set
            q, m = kw.pop("twist_quantiles", (0.5, 99.5)), kw.pop("twist_margin", 10.0)
            kw["twist_limits"] = tuple(map(tuple, motion_twist_limits(body, quantiles=q, margin_deg=m).tolist()))
        plan = FitPlan(body, h.select_full[lvl], FitConfig(**kw))
        t = time.perf_counter()
        pose, betas, _ = fit_body(plan, joints, targets[lvl])
        dt = (time.perf_counter() - t) / len(joints)
        out = body(pose.astype(np.float32), betas.astype(np.float32))
        surface_row(label, out.vertices, out.joints, z["gt_v"], z["gt_j"], root_row, faces, edges, dt)
        if label.startswith("default") and a.breakdown and body.num_joints == len(sum(PARTS.values(), [])):
            default_fit = pose, betas
        if label.startswith("default") and a.render:
            idx = [int(i) for i in a.render_samples.split(",")]
            render_rows(a.render, [m[idx] for m in (z["gt_v"], z["full"], out.vertices)], body.faces, root_row)
    if a.breakdown and default_fit is not None:
        breakdown(body, z, *default_fit, shard_params(a.shards, z["gt_v"]), root_row, faces, edges)


def render_rows(path, meshes, faces, root_row, size=256):
    """One row per mesh set (P, V, 3): front and side (turned 90 deg about y) views side by side."""
    import cv2

    from smpl_layer.rotations import axis_angle_to_matrix
    from synth.render.crops import render_shaded

    side = axis_angle_to_matrix(np.array([0, np.pi / 2, 0.0])).astype(np.float32)
    cam = np.tile(np.array([[size / 2.56, 1.28, 1.28]], np.float32), (len(meshes[0]), 1))  # pixels, 2.56 m square
    rows = []
    for m in meshes:
        m = m - np.einsum("v,bvc->bc", root_row, m.astype(np.float64))[:, None].astype(np.float32)
        front, turned = render_shaded(m, faces, cam, (size, size)), render_shaded(m @ side.T, faces, cam, (size, size))
        rows.append(np.concatenate([np.concatenate(pair, 1) for pair in zip(front, turned)], 1))
    img = np.concatenate(rows, 0)
    img = cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2), interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 9])


if __name__ == "__main__":
    main()
