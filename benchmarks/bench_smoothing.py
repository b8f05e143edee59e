"""What ``predict --sequence --smooth`` removes and what it costs: jitter, error and lag of the One-Euro filter.

A known motion (shipped CMU clips at 30 fps, the open body, mean shape) gets noise
like a per-frame predictor's (each joint rotation turned by a random rotation of
``--noise-deg`` std per axis, the pelvis moved by ``--noise-cm``), and is smoothed by
``train.predict.smoothing.smooth_track`` with several settings. Per setting, over all joints
and frames (the first second left out: the filter starts from the first frame):

* jitter: mean |frame-to-frame acceleration| of the joints, mm / frame^2 (world
  positions, pelvis included), of the clean, the noisy and the smoothed motion;
* error: mean joint position error against the clean motion, mm;
* lag: the shift (frames, to 0.1 by parabolic interpolation) that maximises the
  cross-correlation of the smoothed joint velocities with the clean ones.

    python benchmarks/bench_smoothing.py [--clips 6] [--frames 240]
    python benchmarks/bench_smoothing.py --predicted [--noise-px 2]

``--predicted``: the same clips as videos of one person for the shipped checkpoint instead
of parameter noise: the open body's COCO-17 keypoints projected orthographically (250 px
per metre, drifting across the image) plus ``--noise-px`` of Gaussian pixel noise, predicted
frame by frame (``predict_persons``), made a track (``track_motions``) with and without the
filter; joints root-relative in the tracks' y-up world against the true ones.
"""
import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

from smpl_layer import BodyModel  # noqa: E402
from smpl_layer.rotations import axis_angle_to_matrix, matrix_to_axis_angle  # noqa: E402
from synth.motion.motion_file import SHIPPED, read_motion_set  # noqa: E402
from train.predict.smoothing import OneEuroConfig, smooth_track  # noqa: E402

FPS = 30.0
SETTINGS = [(f"min_cutoff {m:g}, beta {b:g}" + (" (default)" if (m, b) == (0.5, 4.0) else ""), OneEuroConfig(m, b))
            for m, b in ((0.5, 4.0), (1.0, 0.5), (1.0, 2.0), (1.0, 4.0), (0.5, 2.0), (2.0, 2.0), (1.0, 8.0),
                         (0.3, 8.0))]


def clip_at_30(ms, c, frames):
    """(T, 72), (T, 3) of clip c resampled (nearest frame) to 30 fps."""
    pose, trans = ms.clip(c)
    idx = np.round(np.arange(0, len(pose), ms.fps[c] / FPS)).astype(int)
    idx = idx[idx < len(pose)][:frames]
    return np.asarray(pose, np.float64)[idx], np.asarray(trans, np.float64)[idx]


def noisy(pose, trans, rng, deg, cm):
    T = len(pose)
    R = axis_angle_to_matrix(pose.reshape(T, 24, 3))
    turn = axis_angle_to_matrix(rng.normal(0, np.radians(deg), (T, 24, 3)))
    return matrix_to_axis_angle(R @ turn).reshape(T, 72), trans + rng.normal(0, cm / 100, trans.shape)


def joints(body, pose, trans):
    return body(pose, np.zeros((len(pose), 10)), trans, return_vertices=False).joints.astype(np.float64)


def lag_frames(clean, other, max_lag=10):
    """Shift maximising the cross-correlation of velocities (T, ...) of ``other`` against ``clean``."""
    a = np.diff(clean, axis=0).reshape(len(clean) - 1, -1)
    b = np.diff(other, axis=0).reshape(len(other) - 1, -1)
    a, b = a - a.mean(0), b - b.mean(0)
    lags = np.arange(-max_lag, max_lag + 1)
    cc = np.array([np.sum(a[max_lag:-max_lag] * b[max_lag + k:len(b) - max_lag + k]) for k in lags])
    k = int(np.argmax(cc))
    if 0 < k < len(cc) - 1:  # parabolic peak
        y0, y1, y2 = cc[k - 1], cc[k], cc[k + 1]
        return float(lags[k] + 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2))
    return float(lags[k])


def predicted_runs(body, ms, args):
    """Per clip {name: (T, 24, 3) root-relative joints}: the truth and the checkpoint's tracks."""
    from smpl_layer.rotations import axis_angle_to_matrix, matrix_to_axis_angle
    from synth.geometry import CANONICAL
    from train.data.keypoint_files import Persons, select_persons
    from train.predict.persons import PredictConfig, predict_persons
    from train.predict.track_motion import TrackConfig, track_motions
    from train.tasks.weights import load_task

    task = load_task("default").task
    rng = np.random.default_rng(1)
    out = []
    for c in range(args.clips):
        pose, _ = clip_at_30(ms, c, args.frames)
        T = len(pose)
        cam = pose.copy()
        cam[:, :3] = matrix_to_axis_angle(CANONICAL @ axis_angle_to_matrix(pose[:, :3]))
        kp, jc = body.keypoints(cam, np.zeros((T, 10)), keypoint_set="coco17", return_joints=True)
        uv = 250.0 * (kp[..., :2] - jc[:, :1, :2]) + np.stack([320 + 60 * np.sin(np.arange(T) / 40.0),
                                                               np.full(T, 300.0)], 1)[:, None]
        uv = uv + rng.normal(0, args.noise_px, uv.shape)
        kps = np.concatenate([uv, np.ones(uv.shape[:2] + (1,))], -1)
        persons = Persons("video", "coco-results", list(range(T)), np.zeros(T, np.int64), kps,
                          np.full((T, 4), np.nan), np.ones(T), [""] * T)
        preds, _ = predict_persons(task, persons, select_persons(persons), PredictConfig(progress=False))
        truth = joints(body, pose, np.zeros((T, 3)))
        runs = {"truth": truth - truth[:, :1]}
        for name, cfg in [("predicted", None)] + SETTINGS[:3]:
            m = track_motions(preds, np.arange(T), np.zeros(T, np.int64), ["t"], TrackConfig(smooth=cfg))[0]
            j = body(m.pose, np.tile(m.shape, (T, 1)), return_vertices=False).joints.astype(np.float64)
            runs[name] = j - j[:, :1]
        out.append(runs)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--clips", type=int, default=6)
    ap.add_argument("--frames", type=int, default=240)
    ap.add_argument("--noise-deg", type=float, default=3.0)
    ap.add_argument("--noise-cm", type=float, default=2.0)
    ap.add_argument("--predicted", action="store_true", help="the shipped checkpoint's tracks of synthetic videos")
    ap.add_argument("--noise-px", type=float, default=2.0)
    args = ap.parse_args()
    body = BodyModel.load("open")
    if args.predicted:
        return report_predicted(body, args)
    ms = read_motion_set(SHIPPED["cmu"])
    rng = np.random.default_rng(0)
    rows = {name: [] for name in ["clean", "noisy"] + [n for n, _ in SETTINGS]}
    for c in range(args.clips):
        pose, trans = clip_at_30(ms, c, args.frames)
        p_n, t_n = noisy(pose, trans, rng, args.noise_deg, args.noise_cm)
        J = joints(body, pose, trans)
        skip = int(FPS)
        runs = {"clean": J, "noisy": joints(body, p_n, t_n)}
        for name, cfg in SETTINGS:
            p_s, _, t_s = smooth_track(p_n, np.zeros((len(p_n), 10)), t_n, FPS, cfg)
            runs[name] = joints(body, p_s, t_s)
        for name, X in runs.items():
            acc = np.linalg.norm(np.diff(X[skip:], 2, axis=0), axis=-1).mean() * 1000
            err = np.linalg.norm(X[skip:] - J[skip:], axis=-1).mean() * 1000
            rows[name].append((acc, err, lag_frames(J[skip:], X[skip:])))
    print(f"{args.clips} CMU clips x {args.frames} frames at 30 fps; noise {args.noise_deg} deg per joint axis, "
          f"{args.noise_cm} cm pelvis")
    print("| motion | jitter (mm/frame^2) | joint error vs clean (mm) | lag (frames) |")
    print("|---|---:|---:|---:|")
    for name, r in rows.items():
        a = np.array(r)
        print(f"| {name} | {a[:, 0].mean():.2f} | {a[:, 1].mean():.1f} | {a[:, 2].mean():.1f} |")


def report_predicted(body, args):
    ms = read_motion_set(SHIPPED["cmu"])
    runs = predicted_runs(body, ms, args)
    skip = int(FPS)
    print(f"{args.clips} CMU clips x {args.frames} frames at 30 fps as videos, exact 2D + {args.noise_px} px noise, "
          "default checkpoint; root-relative joints")
    print("| motion | jitter (mm/frame^2) | joint error vs truth (mm) | lag (frames) |")
    print("|---|---:|---:|---:|")
    for name in runs[0]:
        r = []
        for run in runs:
            J, X = run["truth"][skip:], run[name][skip:]
            r.append((np.linalg.norm(np.diff(X, 2, axis=0), axis=-1).mean() * 1000,
                      np.linalg.norm(X - J, axis=-1).mean() * 1000, lag_frames(J, X)))
        a = np.array(r)
        print(f"| {name} | {a[:, 0].mean():.2f} | {a[:, 1].mean():.1f} | {a[:, 2].mean():.1f} |")


if __name__ == "__main__":
    main()
