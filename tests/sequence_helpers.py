"""A synthetic video for the sequence tests: two persons walking across each other, one missing for a frame.

Person 0 walks left to right near the camera (large), person 1 right to left farther
back (smaller, higher in the image); their boxes overlap for several frames in the
middle. Their bodies are the open body posed by shipped CMU motion (camera frame:
root orientation R0 = Rx(180 deg) times the y-up one) and projected orthographically
with a known scale per person, so the 2D keypoints are exact.
"""
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from smpl_layer import BodyModel
from smpl_layer.rotations import axis_angle_to_matrix, matrix_to_axis_angle
from synth.geometry import CANONICAL
from synth.motion.motion_file import SHIPPED, read_motion_set
from train.data.keypoint_files import BODY25_TO_COCO17

FRAMES = 16
MISSING = (1, 5)  # (person, frame) left out of the video


@dataclass
class Video:
    keypoints: np.ndarray   # (P, T, 17, 3) image pixels, confidence 1
    pose_cam: np.ndarray    # (P, T, 72) camera-frame root orientation
    present: np.ndarray     # (P, T) bool


def camera_pose(pose_world: np.ndarray) -> np.ndarray:
    """(T, 72) y-up world pose -> the same with the root orientation in the camera frame."""
    out = np.array(pose_world, np.float64)
    out[:, :3] = matrix_to_axis_angle(CANONICAL @ axis_angle_to_matrix(out[:, :3]))
    return out


def cmu_clip(clip: int, frames: int, step: int = 2) -> np.ndarray:
    """(frames, 72) float64 y-up world poses of a shipped CMU clip, every ``step``-th frame."""
    ms = read_motion_set(SHIPPED["cmu"])
    pose, _ = ms.clip(clip)
    return np.asarray(pose, np.float64)[: frames * step: step]


def make_video(frames: int = FRAMES) -> Video:
    body = BodyModel.load("open")
    scales, starts, steps, rows = (260.0, 150.0), (200.0, 400.0), (12.0, -10.0), (380.0, 300.0)
    kps, poses = [], []
    for p in range(2):
        pose = camera_pose(cmu_clip(p, frames))
        kp, joints = body.keypoints(pose, np.zeros((frames, 10)), keypoint_set="coco17", return_joints=True)
        kp = kp.astype(np.float64) - joints[:, :1]
        u = scales[p] * kp[..., 0] + (starts[p] + steps[p] * np.arange(frames))[:, None]
        v = scales[p] * kp[..., 1] + rows[p]
        kps.append(np.stack([u, v, np.ones_like(u)], -1))
        poses.append(pose)
    present = np.ones((2, frames), bool)
    present[MISSING] = False
    return Video(np.stack(kps), np.stack(poses), present)


def write_coco_results(video: Video, path, track_ids=None, names: bool = False) -> Path:
    """A COCO results list, frames as image ids (numbers, or names ``frame_0007.jpg``), persons shuffled."""
    rng = np.random.default_rng(3)
    entries = []
    for t in range(video.keypoints.shape[1]):
        order = rng.permutation(2)
        for p in order:
            if not video.present[p, t]:
                continue
            e = {"image_id": f"frame_{t:04d}.jpg" if names else 100 + t, "category_id": 1,
                 "keypoints": video.keypoints[p, t].ravel().tolist(), "score": 0.9}
            if track_ids is not None:
                e["track_id"] = track_ids[p]
            entries.append(e)
    Path(path).write_text(json.dumps(entries))
    return Path(path)


def write_openpose_folder(video: Video, folder) -> Path:
    """One BODY_25 file per frame, ``clip_000000000007_keypoints.json``; persons in a shuffled order."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(4)
    for t in range(video.keypoints.shape[1]):
        people = []
        for p in rng.permutation(2):
            if not video.present[p, t]:
                continue
            b25 = np.zeros((25, 3))
            b25[BODY25_TO_COCO17] = video.keypoints[p, t]
            people.append({"pose_keypoints_2d": b25.ravel().tolist()})
        (folder / f"clip_{t:012d}_keypoints.json").write_text(json.dumps({"version": 1.3, "people": people}))
    return folder
