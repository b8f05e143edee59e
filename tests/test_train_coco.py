"""COCO keypoints reader: tiny person_keypoints json + images written here."""
import json

import cv2
import numpy as np

from smpl_layer.keypoints import COCO17_FLIP
from train.data.augment import FlipMaps
from train.data.build import build_source, detect_kind
from train.data.coco import CocoKeypointSource
from train.data.config import AugmentConfig, DataConfig, SourceConfig
from train.data.sample import IMAGENET_MEAN, IMAGENET_STD


def write_coco(root, n_images=2):
    (root / "annotations").mkdir(parents=True)
    (root / "val2017").mkdir()
    rng = np.random.default_rng(0)
    images, anns = [], []
    for i in range(n_images):
        img = np.zeros((120, 160, 3), np.uint8)
        x, y, w, h = 30.0 + 10 * i, 20.0, 60.0, 80.0
        kp = np.zeros((17, 3))
        kp[:, 0] = rng.uniform(x + 5, x + w - 5, 17)
        kp[:, 1] = rng.uniform(y + 5, y + h - 5, 17)
        kp[:, 2] = 2
        kp[3:5, 2] = 0  # two unlabelled keypoints
        kp[3:5, :2] = 0
        # a white 3x3 dot at keypoint 0 (continuous coords: pixel c covers [c, c+1))
        c, r = int(kp[0, 0]), int(kp[0, 1])
        img[r - 1:r + 2, c - 1:c + 2] = 255
        kp[0, :2] = [c + 0.5, r + 0.5]
        cv2.imwrite(str(root / "val2017" / f"{i:012d}.jpg"), img)
        images.append({"id": i, "file_name": f"{i:012d}.jpg", "width": 160, "height": 120})
        anns.append({"id": 10 + i, "image_id": i, "iscrowd": 0, "bbox": [x, y, w, h],
                     "num_keypoints": 15, "keypoints": kp.ravel().tolist(), "category_id": 1})
    anns.append({"id": 99, "image_id": 0, "iscrowd": 1, "bbox": [0, 0, 50, 50], "keypoints": [0] * 51})
    (root / "annotations" / "person_keypoints_val2017.json").write_text(
        json.dumps({"images": images, "annotations": anns, "categories": [{"id": 1, "name": "person"}]}))
    return root


def test_coco_crops_and_keypoints_line_up(tmp_path):
    root = write_coco(tmp_path / "coco")
    assert detect_kind(str(root)) == "coco"
    src = CocoKeypointSource(root, image_size=64)
    assert len(src) == 2  # the crowd annotation is skipped
    s = src.get(0)
    assert s["image"].shape == (3, 64, 64) and s["has_image"] == 1 and s["has_3d"] == 0 and s["has_2d"] == 1
    assert s["keypoint_visibility"].tolist()[3:5] == [0, 0] and s["keypoints_2d"][3, 2] == 0
    # the brightest crop pixel is where keypoint 0 lands (x_n = 2u/W - 1)
    img = s["image"].transpose(1, 2, 0) * IMAGENET_STD + IMAGENET_MEAN
    r, c = np.unravel_index(np.argmax(img.sum(-1)), img.shape[:2])
    u = (s["keypoints_2d_target"][0] + 1) * 32
    assert abs(u[0] - (c + 0.5)) < 1.5 and abs(u[1] - (r + 0.5)) < 1.5
    assert np.allclose(s["keypoints_2d"][:, :2], s["keypoints_2d_target"])


def test_coco_flip_swaps_left_right(tmp_path):
    root = write_coco(tmp_path / "coco")
    src = CocoKeypointSource(root, image_size=64, augment=AugmentConfig(flip_prob=1.0),
                             flip_maps=FlipMaps(keypoints=COCO17_FLIP))
    a, b = CocoKeypointSource(root, image_size=64).get(0), src.get(0, np.random.default_rng(0))
    np.testing.assert_allclose(b["keypoints_2d_target"][6], a["keypoints_2d_target"][5] * [-1, 1], atol=1e-6)
    np.testing.assert_allclose(b["image"], a["image"][:, :, ::-1], atol=1e-5)


def test_coco_through_config(tmp_path):
    root = write_coco(tmp_path / "coco")
    src = build_source("coco", SourceConfig(path=str(root)), DataConfig(), None, "train")
    assert src.kind == "coco" and len(src) == 2
