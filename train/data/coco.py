"""COCO keypoints (``person_keypoints_*.json`` + image folder) as a 2D-only image source.

``path`` is the json file or a folder holding it (at the top or in
``annotations/``).  Images are looked up in ``<root>/<split>/``,
``<root>/images/<split>/``, ``<root>/images/`` and ``<root>/`` (``split`` from
the json name, e.g. ``train2017``), where root is the folder above
``annotations/``.

Every person annotation with ``iscrowd == 0``, at least ``min_keypoints``
labelled keypoints and a box of at least ``min_box`` pixels becomes one
sample: a square crop around the box (side = ``box_scale`` x the longer box
side, :func:`train.data.crop.crop_from_box`), resized to ``image_size``.
Labelled keypoints (v = 1 or 2) have visibility 1, the others 0; the 2D labels are both the keypoint-branch input
and the L_proj / L_map target.  No 3D (``has_3d = 0``).  The COCO keypoint
order is the coco17 set of the body model.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np

from .augment import augment_sample
from .crop import BOX_SCALE, crop_from_box
from .images import crop_square, read_image, to_network
from .sample import make_sample

__all__ = ["CocoKeypointSource", "find_coco_json"]


def find_coco_json(path) -> List[Path]:
    p = Path(path)
    if p.is_file():
        return [p]
    files = sorted(p.glob("person_keypoints_*.json")) + sorted(p.glob("annotations/person_keypoints_*.json"))
    if not files:
        raise ValueError(f"{path}: no person_keypoints_*.json")
    return files


class CocoKeypointSource:
    def __init__(self, path, name: str = "coco", augment=None, flip_maps=None, image_size: int = 224,
                 max_samples: int = 0, min_keypoints: int = 4, min_box: float = 16.0, box_scale: float = BOX_SCALE):
        self.name, self.augment, self.flip_maps = name, augment, flip_maps
        self.image_size, self.box_scale = int(image_size), float(box_scale)
        self.items: List[Dict] = []
        for jf in find_coco_json(path):
            self._read(jf, min_keypoints, min_box)
        if max_samples:
            self.items = self.items[:max_samples]

    def _read(self, jf: Path, min_keypoints: int, min_box: float):
        try:
            data = json.loads(jf.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise ValueError(f"{jf}: not a readable COCO json ({e})") from None
        for key in ("images", "annotations"):
            if key not in data:
                raise ValueError(f"{jf}: no {key!r} in the COCO json")
        split = jf.stem.replace("person_keypoints_", "")
        root = jf.parent.parent if jf.parent.name == "annotations" else jf.parent
        dirs = [root / split, root / "images" / split, root / "images", root]
        files = {im["id"]: im["file_name"] for im in data["images"]}
        for ann in data["annotations"]:
            kp = np.asarray(ann.get("keypoints", []), np.float32).reshape(-1, 3)
            if ann.get("iscrowd", 0) or kp.shape[0] != 17:
                continue
            if int((kp[:, 2] > 0).sum()) < min_keypoints:
                continue
            x, y, w, h = (float(v) for v in ann["bbox"])
            if max(w, h) < min_box:
                continue
            fname = files.get(ann["image_id"])
            if fname is None:
                continue
            self.items.append({"file": fname, "dirs": dirs, "box": (x, y, w, h), "keypoints": kp,
                               "sequence": f"{split}/{fname}"})

    def __len__(self):
        return len(self.items)

    def _path(self, it) -> Path:
        for d in it["dirs"]:
            p = d / it["file"]
            if p.exists():
                return p
        raise OSError(f"{self.name}: image {it['file']} not found in {', '.join(str(d) for d in it['dirs'])}")

    def get(self, index: int, rng: Optional[np.random.Generator] = None) -> Dict:
        it = self.items[index]
        img = read_image(self._path(it))
        box = crop_from_box(it["box"], self.box_scale)
        crop = crop_square(img, float(box.cx), float(box.cy), float(box.side), self.image_size)
        kp = it["keypoints"]
        vis = (kp[:, 2] > 0).astype(np.float32)
        norm = (box.to_normalized(kp[:, :2]) * vis[:, None]).astype(np.float32)
        inp = np.concatenate([norm, vis[:, None]], 1)
        s = make_sample(inp.copy(), norm, vis, image=None, sequence=it["sequence"])
        s["image"] = crop
        if rng is not None and self.augment is not None:
            augment_sample(s, self.augment, rng, self.flip_maps, self.image_size)
        s["keypoints_2d_target"] = s["keypoints_2d_target"] * s["keypoint_visibility"][:, None]
        s["image"] = to_network(s["image"])
        s["has_image"] = np.float32(1)
        return s
