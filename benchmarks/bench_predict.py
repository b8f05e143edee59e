"""Throughput of `xformer predict` (keypoint branch) on this CPU: persons per second.

    python benchmarks/bench_predict.py                     # open body model, 2000 persons
    python benchmarks/bench_predict.py --persons 5000 --threads 1 --json out.json

The network is the ``keypoint_mocap`` configuration (keypoint-only, open body model,
COCO-17 input) with untrained weights: speed does not depend on the weights.  The input
is a COCO results file (what MMPose writes, no boxes) of posed open-body persons.

Rows: the whole command as a user runs it (a fresh ``xformer predict`` process: start-up,
checkpoint load, reading, selection, the network, the body-model fit, writing
``predictions.npz``), and, in this process, ``predict_persons`` (crop, network, the fit of
pose and betas, the body model's mesh, re-projection) at several batch sizes, the same
without the parameters (``PredictConfig(body_model=False)``: the network's own up-sampled
mesh) at batch 64, with the reading and writing timed apart.  Sequences (``sequence_rows``):
the same number of persons as one video (two persons a frame, CMU motion, the file's track
ids), the whole command with ``--sequence`` and with ``--sequence --smooth``, and the tracks
alone (linking, motions, AMASS files) without and with the One-Euro filter.  Best of
``--rounds`` (other jobs on the cores only make a round slower), as wall time and as CPU
time of this process and its children
(on a shared machine the wall time is inflated; with one thread the CPU time is what an
idle core takes).  No peer here recovers meshes from 2D on a CPU; the network
alone is compared against itself at batch 1 (``benchmarks/bench_infer.py`` times it in
detail).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def write_results(path: Path, n: int, seed: int = 0) -> Path:
    """A COCO results list of ``n`` posed open-body persons (keypoints projected, scores 0.9)."""
    from smpl_layer import BodyModel

    body = BodyModel.load("open")
    rng = np.random.default_rng(seed)
    pose = rng.normal(0, 0.2, (n, 3 * body.num_joints)).astype(np.float32)
    pose[:, :3] = 0
    kp = body.keypoints(pose, keypoint_set="coco17") * np.array([1.0, -1.0, -1.0])
    uv = rng.uniform(150, 500, (n, 1, 2)) + rng.uniform(120, 250, (n, 1, 1)) * kp[..., :2]
    rows = [{"image_id": int(i // 3), "category_id": 1, "score": 0.9,
             "keypoints": np.concatenate([uv[i], np.full((17, 1), 0.9)], 1).ravel().round(2).tolist()}
            for i in range(n)]
    path.write_text(json.dumps(rows))
    return path


def write_sequence_results(path: Path, n: int) -> Path:
    """A COCO results list of one video: two persons per frame (n / 2 frames) walking by, posed by CMU motion."""
    from smpl_layer import BodyModel
    from synth.motion.motion_file import SHIPPED, read_motion_set

    body = BodyModel.load("open")
    clips = read_motion_set(SHIPPED["cmu"])
    frames = max(1, n // 2)
    rows = []
    for k in range(2):
        pose = np.asarray(clips.clip(k)[0], np.float32)
        pose = pose[np.arange(frames) % len(pose)]
        pose[:, :3] = 0
        kp = body.keypoints(pose, keypoint_set="coco17") * np.array([1.0, -1.0, -1.0])
        x = 150 + 300 * k + 100 * np.sin(np.arange(frames) / 50.0)
        uv = np.stack([x, np.full(frames, 300.0)], 1)[:, None] + 200 * kp[..., :2]
        rows += [{"image_id": int(t), "category_id": 1, "score": 0.9, "track_id": k,
                  "keypoints": np.concatenate([uv[t], np.full((17, 1), 0.9)], 1).ravel().round(2).tolist()}
                 for t in range(frames)]
    rows.sort(key=lambda r: r["image_id"])
    path.write_text(json.dumps(rows[:n]))
    return path


def sequence_rows(a, ck: Path, tmp: Path, env, loaded):
    """``predict --sequence`` with and without ``--smooth``: the whole command, and the tracks alone in this process."""
    from train.data.keypoint_files import read_keypoint_file, select_persons
    from train.predict.persons import PredictConfig, predict_persons
    from train.predict.sequence import sequence_frames
    from train.predict.smoothing import OneEuroConfig
    from train.predict.track_motion import TrackConfig
    from train.predict.track_outputs import SequenceConfig, write_tracks

    res = write_sequence_results(tmp / "sequence.json", a.persons)
    rows = []
    for extra in ((), ("--smooth",)):
        cmd = [sys.executable, "-m", "tools.cli", "predict", str(ck), "--keypoints", str(res), "--out",
               str(tmp / "seq_out"), "--quiet", "--threads", str(a.threads), "--sequence", *extra]

        def command():
            r = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=ROOT)
            if r.returncode:
                raise SystemExit(r.stderr)
        rows.append((" ".join(["xformer predict --sequence", *extra, "(whole process)"]), *best_of(command, a.rounds)))
    persons = read_keypoint_file(res)
    frames = sequence_frames(res, persons)
    preds, _ = predict_persons(loaded.task, persons, select_persons(persons), PredictConfig(progress=False))
    body = loaded.task.body
    for label, smooth in (("tracks: link + files", None), ("tracks: link + smooth + files", OneEuroConfig())):
        cfg = SequenceConfig(motion=TrackConfig(smooth=smooth))
        rows.append((label, *best_of(lambda: write_tracks(preds, persons, frames, body, tmp / "tracks", cfg),
                                     a.rounds)))
    return rows


def make_checkpoint(path: Path) -> Path:
    import torch

    from tools.cmd_train import resolve_config_path
    from train.config import load_config
    from train.tasks.spec import build_task, spec_from_config
    from train.tasks.weights import WEIGHTS_FORMAT

    cfg = load_config(resolve_config_path("keypoint_mocap"))
    spec = spec_from_config(cfg)
    task = build_task(spec)
    torch.save({"format": WEIGHTS_FORMAT, "model": task.model.state_dict(), "model_spec": spec,
                "config_json": "{}", "card_json": "{}", "step": 0}, path)
    return path


def best_of(fn, rounds):
    """(best wall seconds, best CPU seconds of this process and its children) over ``rounds``."""
    import resource

    def cpu():
        own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
        return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime

    wall = cpu_best = float("inf")
    for _ in range(rounds):
        t0, c0 = time.perf_counter(), cpu()
        fn()
        wall, cpu_best = min(wall, time.perf_counter() - t0), min(cpu_best, cpu() - c0)
    return wall, cpu_best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--persons", type=int, default=2000)
    ap.add_argument("--batch-sizes", default="1,16,64,256")
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--json", help="also write the numbers here")
    a = ap.parse_args(argv)
    import torch

    from train.data.keypoint_files import read_keypoint_file, select_persons
    from train.predict.persons import PredictConfig, predict_persons
    from train.tasks.weights import load_task

    torch.set_num_threads(a.threads)
    tmp = Path(tempfile.mkdtemp(prefix="bench_predict_"))
    res = write_results(tmp / "results.json", a.persons)
    ck = make_checkpoint(tmp / "weights.pt")
    rows = []

    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS=str(a.threads))
    cmd = [sys.executable, "-m", "tools.cli", "predict", str(ck), "--keypoints", str(res), "--out",
           str(tmp / "out"), "--quiet", "--threads", str(a.threads)]

    def command():
        r = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=ROOT)
        if r.returncode:
            raise SystemExit(r.stderr)
    rows.append(("xformer predict (whole process, batch 64)", *best_of(command, a.rounds)))

    loaded = load_task(str(ck))
    rows.append(("read + check the JSON", *best_of(lambda: read_keypoint_file(res), a.rounds)))
    persons = read_keypoint_file(res)
    sel = select_persons(persons)
    for bs in (int(b) for b in a.batch_sizes.split(",")):
        cfg = PredictConfig(batch_size=bs, progress=False)
        rows.append((f"predict_persons, batch {bs}", *best_of(lambda: predict_persons(loaded.task, persons, sel, cfg),
                                                               a.rounds)))
        if bs == 64:  # the path without the parameters, beside it in the same run
            plain = PredictConfig(batch_size=bs, progress=False, body_model=False)
            rows.append(("  same, network mesh (no pose/betas)",
                         *best_of(lambda: predict_persons(loaded.task, persons, sel, plain), a.rounds)))
    preds, _ = predict_persons(loaded.task, persons, sel, PredictConfig(progress=False))
    rows.append(("write predictions.npz", *best_of(lambda: preds.save(tmp / "p.npz"), a.rounds)))
    rows += sequence_rows(a, ck, tmp, env, loaded)

    print(f"{a.persons} persons, open body model ({loaded.task.assets.num_vertices} vertices), keypoint branch, "
          f"{a.threads} thread(s), load average {os.getloadavg()[0]:.1f}, torch {torch.__version__}")
    print("per wall second (what this run saw) and per CPU second (what an idle core gives; all threads counted)")
    print(f"{'':45s}{'persons/s':>11s}{'wall s':>9s}{'persons/CPU-s':>15s}{'CPU s':>8s}")
    for label, wall, cpu in rows:
        print(f"{label:45s}{a.persons / wall:11.0f}{wall:9.2f}{a.persons / max(cpu, 1e-9):15.0f}{cpu:8.2f}")
    if a.json:
        Path(a.json).write_text(json.dumps([{"row": r, "wall_s": w, "cpu_s": c, "persons": a.persons}
                                            for r, w, c in rows], indent=1))
    import shutil

    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
