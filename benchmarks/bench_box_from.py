"""Which crop `xformer predict` should take by default: the file's (detector) box or the keypoints' box.

    python benchmarks/bench_box_from.py                   # every 10th frame of the held-out CMU clips
    python benchmarks/bench_box_from.py --every 5 --json out.json

Persons: frames of the held-out clips (split ``val``) of the shipped CMU motion set, posed
with the open body model (the shipped checkpoint's), turned to a random heading, placed
3-7 m in front of a pinhole camera (1280 x 720, focal 1000 px) anywhere in the frame; their
COCO-17 keypoints and mesh are projected.  The file's box is **detector-like**: the tight
box of the projected mesh (what a person detector trained on COCO's boxes, which enclose
the whole body, aims at: looser than the joints, mostly above the head and below the
ankles), exact and with detector noise (each side scaled by exp(N(0, 0.08)), the centre
moved by N(0, 0.05) of the box size).  The same persons then go through the shipped
checkpoint as a user runs it (``xformer predict default --box-from file | keypoints`` in a
subprocess) and MPJPE / PA-MPJPE (mm, 24 joints, root-relative camera frame) are taken
against the posed body's joints; the difference is paired (same persons), with its
standard error.  ``--checkpoint`` compares another network the same way (e.g. one whose
keypoint branch takes the crop's coordinates as they are: ``normalize_input: false``).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

SIZE = (720, 1280)          # height, width
FOCAL = 1000.0
RX_PI = np.array([1.0, -1.0, -1.0])


def persons(every: int, seed: int):
    """Keypoints (N, 17, 2) px, mesh boxes (N, 4) xywh px, joints (N, 24, 3) root-relative camera frame."""
    from smpl_layer import BodyModel
    from smpl_layer.rotations import axis_angle_to_matrix, matrix_to_axis_angle
    from synth.motion.motion_file import read_motion_set

    ms = read_motion_set(ROOT / "synth" / "data" / "cmu_mb.npz")
    rows = np.concatenate([np.arange(ms.offsets[c], ms.offsets[c + 1], every)
                           for c in range(len(ms.names)) if ms.split[c] != "train"])
    pose = ms.pose[rows].astype(np.float64)
    rng = np.random.default_rng(seed)
    n = len(rows)
    yaw = rng.uniform(-np.pi, np.pi, n)
    turn = axis_angle_to_matrix(np.stack([np.zeros(n), yaw, np.zeros(n)], 1))
    pose[:, :3] = matrix_to_axis_angle(turn @ axis_angle_to_matrix(pose[:, :3]))
    body = BodyModel.load("open")
    out = body(pose.astype(np.float32))
    kp = body.keypoints(pose.astype(np.float32), keypoint_set="coco17")
    root = out.joints[:, :1].astype(np.float64)
    depth = rng.uniform(3.0, 7.0, n)
    h, w = SIZE
    # the pelvis anywhere its body stays in the frame (about 1 m of margin at that depth)
    half_w, half_h = (w / 2) / FOCAL * depth - 0.9, (h / 2) / FOCAL * depth - 1.0
    place = np.stack([rng.uniform(-1, 1, n) * np.maximum(half_w, 0), rng.uniform(-1, 1, n) * np.maximum(half_h, 0),
                      depth], 1)[:, None]

    def cam(points):
        return (points.astype(np.float64) - root) * RX_PI + place

    def project(p):
        return np.stack([w / 2 + FOCAL * p[..., 0] / p[..., 2], h / 2 + FOCAL * p[..., 1] / p[..., 2]], -1)

    uv_kp = project(cam(kp))
    uv_mesh = project(cam(out.vertices))
    lo, hi = uv_mesh.min(1), uv_mesh.max(1)
    boxes = np.concatenate([lo, hi - lo], 1)
    joints = (out.joints.astype(np.float64) - root) * RX_PI
    return uv_kp, boxes, joints, rng


def noisy(boxes: np.ndarray, rng) -> np.ndarray:
    c = boxes[:, :2] + boxes[:, 2:] / 2
    size = boxes[:, 2:] * np.exp(rng.normal(0, 0.08, boxes[:, 2:].shape))
    c = c + rng.normal(0, 0.05, c.shape) * boxes[:, 2:]
    return np.concatenate([c - size / 2, size], 1)


def write_annotations(path: Path, uv: np.ndarray, boxes: np.ndarray) -> Path:
    h, w = SIZE
    anns = [{"id": i + 1, "image_id": i + 1, "category_id": 1, "iscrowd": 0, "num_keypoints": 17,
             "bbox": boxes[i].tolist(), "keypoints": np.concatenate([uv[i], np.full((17, 1), 2.0)], 1).ravel().tolist()}
            for i in range(len(uv))]
    images = [{"id": i + 1, "file_name": f"{i + 1}.jpg", "width": w, "height": h} for i in range(len(uv))]
    path.write_text(json.dumps({"images": images, "annotations": anns}))
    return path


def predict(checkpoint: str, keypoints: Path, out: Path, box_from: str, threads: int):
    cmd = [sys.executable, "-m", "tools.cli", "predict", checkpoint, "--keypoints", str(keypoints), "--out", str(out),
           "--box-from", box_from, "--quiet", "--threads", str(threads)]
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), OPENBLAS_NUM_THREADS="1")
    r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    if r.returncode:
        raise SystemExit(r.stderr)
    z = np.load(out / "predictions.npz")
    if len(z["joints_3d"]) != len(json.loads(keypoints.read_text())["annotations"]):
        raise SystemExit(f"{keypoints}: not every person was predicted ({r.stdout.strip()})")
    return z["joints_3d"].astype(np.float64), z["keypoints_2d"].astype(np.float64)


def errors(pred: np.ndarray, gt: np.ndarray):
    from train.evaluation.protocols import protocol_metrics

    mask = np.ones(gt.shape[:2], bool)
    m = protocol_metrics(pred, gt, mask, pred[:, 0], gt[:, 0])
    return m["mpjpe"], m["pa_mpjpe"]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", default="default", help="checkpoint to compare the crops with")
    p.add_argument("--every", type=int, default=10, help="every N-th frame of the held-out clips")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", help="also write the numbers here")
    a = p.parse_args(argv)
    uv, mesh_boxes, gt, rng = persons(a.every, a.seed)
    kp_lo, kp_hi = uv.min(1), uv.max(1)
    ratio = (mesh_boxes[:, 2:] / (kp_hi - kp_lo)).mean(0)
    rows = {}
    with tempfile.TemporaryDirectory(prefix="bench_box_from_") as tmp:
        tmp = Path(tmp)
        cases = {"file box = mesh box (detector-like)": ("file", mesh_boxes),
                 "file box = mesh box + detector noise": ("file", noisy(mesh_boxes, rng)),
                 "keypoints' box (--box-from keypoints)": ("keypoints", mesh_boxes)}
        for label, (mode, boxes) in cases.items():
            f = write_annotations(tmp / f"{len(rows)}.json", uv, boxes)
            joints, kp2d = predict(a.checkpoint, f, tmp / f"out{len(rows)}", mode, a.threads)
            reproj = np.linalg.norm(kp2d - uv, axis=-1).mean(1) / (kp_hi - kp_lo).max(1) * 100
            rows[label] = (*errors(joints, gt), reproj, joints)
    ref = rows["keypoints' box (--box-from keypoints)"]
    n = len(gt)
    print(f"# {n} persons (held-out CMU clips, every {a.every}th frame), checkpoint {a.checkpoint}, mm; mesh box / "
          f"keypoint box size: {ratio[0]:.2f} wide, {ratio[1]:.2f} high")
    print("| crop | MPJPE | PA-MPJPE | MPJPE minus the keypoints' box (paired, +- s.e.) | largest joint change "
          "(mm) | 2D re-projection error (% of the person's height) |")
    print("| --- | --- | --- | --- | --- | --- |")
    out = {"persons": n, "box_ratio_wh": ratio.tolist(), "rows": {}}
    for label, (mp, pa, rp, joints) in rows.items():
        d = mp - ref[0]
        se = d.std(ddof=1) / np.sqrt(n)
        moved = np.abs(joints - ref[3]).max() * 1000
        print(f"| {label} | {mp.mean():.1f} | {pa.mean():.1f} | {d.mean():+.1f} +- {se:.1f} | {moved:.3f} | "
              f"{rp.mean():.2f} |")
        out["rows"][label] = {"mpjpe": float(mp.mean()), "pa_mpjpe": float(pa.mean()), "mpjpe_minus_keypoints":
                              float(d.mean()), "se": float(se), "max_joint_change_mm": float(moved),
                              "reprojection_pct_height": float(rp.mean())}
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
