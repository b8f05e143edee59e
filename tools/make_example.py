"""Write the shipped example input of `xformer predict`: ``examples/cmu_05_04.json`` + ``.png``.

``python -m tools.make_example [--out examples]`` regenerates both byte for byte (no randomness).

Three persons, in one synthetic 640 x 480 image, are three frames of a held-out clip
(split ``val``) of the shipped CMU motion set ``synth/data/cmu_mb.npz``: CMU subject 5,
trial 4 (licence: synth/data/LICENSE-CMU.txt). Each frame poses the shipped open body
model (neutral, betas 0; Apache-2.0 / CC0) with its root turned to face the camera (its
heading only: lean and tilt stay), stands it 4 m in front of a pinhole camera (focal
600 px, principal point at the centre), and projects its COCO-17 keypoints. The file is
a COCO keypoint annotation file (``images`` with the image's size and file name,
``annotations`` with ``keypoints`` [x, y, 2] x 17 and ``bbox`` [x, y, w, h]: the
keypoints' box widened by 10 % a side, as a person box is larger than its joints).
The image is a plain grey background for ``--overlays``.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

CLIP = "05/05_04"
FRAMES = (40, 140, 240)                 # of the clip: three moments of the motion
X_METRES = (-1.3, 0.0, 1.3)             # the persons side by side
DEPTH_M, FOCAL_PX, SIZE = 4.0, 600.0, (480, 640)   # (height, width)
BOX_MARGIN = 0.10
RX_PI = np.array([1.0, -1.0, -1.0])     # body frame (y up, facing +z) -> camera frame (y down, facing the camera)
NAME = "cmu_05_04"


def face_the_camera(root_aa: np.ndarray) -> np.ndarray:
    """(3,) root axis-angle -> the same rotation without its heading (the turn about the vertical y)."""
    from smpl_layer.rotations import axis_angle_to_matrix, matrix_to_axis_angle, rot_y

    R = axis_angle_to_matrix(root_aa[None])[0]
    fwd = R @ np.array([0.0, 0.0, 1.0])           # where the body faces
    yaw = np.arctan2(fwd[0], fwd[2])
    return matrix_to_axis_angle((rot_y(-yaw) @ R)[None])[0]


def project(points_cam: np.ndarray) -> np.ndarray:
    """(N, 3) camera frame (metres) -> (N, 2) pixels of the pinhole camera."""
    h, w = SIZE
    return np.stack([w / 2 + FOCAL_PX * points_cam[:, 0] / points_cam[:, 2],
                     h / 2 + FOCAL_PX * points_cam[:, 1] / points_cam[:, 2]], 1)


def example_persons(motion_path: Path) -> np.ndarray:
    """(3, 17, 2) pixel keypoints of the example's persons."""
    from smpl_layer import BodyModel
    from synth.motion.motion_file import read_motion_set

    ms = read_motion_set(motion_path)
    c = ms.names.index(CLIP)
    if ms.split[c] == "train":
        raise SystemExit(f"{motion_path}: clip {CLIP} is a training clip; the example must be held out")
    pose = ms.pose[ms.offsets[c] + np.asarray(FRAMES)].astype(np.float64)
    for p in pose:
        p[:3] = face_the_camera(p[:3])
    body = BodyModel.load("open")
    kp, joints = body.keypoints(pose.astype(np.float32), keypoint_set="coco17", return_joints=True)
    out = []
    for k in range(len(FRAMES)):
        pts = (kp[k].astype(np.float64) - joints[k, 0]) * RX_PI  # pelvis at the origin, camera axes
        pts += np.array([X_METRES[k], 0.15, DEPTH_M])             # a little low: the feet inside the frame
        out.append(project(pts))
    return np.stack(out)


def coco_file(uv: np.ndarray) -> dict:
    h, w = SIZE
    anns = []
    for k, pts in enumerate(uv):
        lo, hi = pts.min(0), pts.max(0)
        pad = BOX_MARGIN * (hi - lo)
        box = np.concatenate([lo - pad, hi - lo + 2 * pad])
        kps = np.concatenate([pts, np.full((17, 1), 2.0)], 1)
        anns.append({"id": k + 1, "image_id": 1, "category_id": 1, "iscrowd": 0, "num_keypoints": 17,
                     "bbox": [round(float(v), 2) for v in box], "area": round(float(box[2] * box[3]), 2),
                     "keypoints": [round(float(v), 2) for v in kps.ravel()]})
    from smpl_layer import COCO17

    return {"info": {"description": f"xformer-mocap example: three frames of CMU clip {CLIP} (held out), "
                                    "the open body model, COCO-17 keypoints projected by a pinhole camera",
                     "licence": "CMU Graphics Lab Motion Capture Database terms (synth/data/LICENSE-CMU.txt); "
                                "open body model Apache-2.0 / CC0"},
            "images": [{"id": 1, "file_name": f"{NAME}.png", "width": w, "height": h}],
            "annotations": anns,
            "categories": [{"id": 1, "name": "person", "keypoints": list(COCO17)}]}


def background() -> np.ndarray:
    h, w = SIZE
    return np.full((h, w, 3), 96, np.uint8)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.make_example", description=__doc__.splitlines()[0])
    root = Path(__file__).resolve().parents[1]
    p.add_argument("--out", default=str(root / "examples"), help="folder to write into")
    p.add_argument("--motion", default=str(root / "synth" / "data" / "cmu_mb.npz"), help="the CMU motion set")
    a = p.parse_args(argv)
    import cv2

    from synth.atomic_io import write_atomic

    out = Path(a.out)
    data = coco_file(example_persons(Path(a.motion)))
    write_atomic(out / f"{NAME}.json", json.dumps(data, indent=1) + "\n")
    ok, buf = cv2.imencode(".png", background())
    write_atomic(out / f"{NAME}.png", buf.tobytes())
    print(f"written {out / (NAME + '.json')} and {out / (NAME + '.png')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
