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

from synth.shards.check import BadFile, format_bad

from .augment import augment_sample
from .crop import BOX_SCALE, crop_from_box
from .images import crop_square, read_image, to_network
from .integrity import DataChecks, DataReadError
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
                 max_samples: int = 0, min_keypoints: int = 4, min_box: float = 16.0, box_scale: float = BOX_SCALE,
                 checks: Optional[DataChecks] = None, where: str = ""):
        self.name, self.augment, self.flip_maps = name, augment, flip_maps
        self.image_size, self.box_scale = int(image_size), float(box_scale)
        self.items: List[Dict] = []
        bad: List[BadFile] = []
        for jf in find_coco_json(path):
            try:
                self._read(jf, min_keypoints, min_box)
            except ValueError as e:
                bad.append(BadFile(str(jf), str(e)))
        bad += self._drop_missing_images()
        if checks is None and bad:
            raise ValueError(format_bad(bad))
        if checks is not None:
            checks.add(where or f"{name} ({path})", bad)
        if max_samples:
            self.items = self.items[:max_samples]

    def _drop_missing_images(self) -> List[BadFile]:
        """Annotations whose image file is absent: one bad file per image, with its sample count."""
        found: Dict[str, Optional[Path]] = {}
        keep, missing = [], {}
        for it in self.items:
            key = it["file"]
            if key not in found:
                found[key] = next((d / key for d in it["dirs"] if (d / key).is_file()), None)
            if found[key] is None:
                missing.setdefault(key, [it["dirs"], 0])[1] += 1
            else:
                it["path"] = found[key]
                keep.append(it)
        self.items = keep
        return [BadFile(str(dirs[0] / f), f"image not found (looked in {', '.join(str(d) for d in dirs)})", n)
                for f, (dirs, n) in missing.items()]

    def _read(self, jf: Path, min_keypoints: int, min_box: float):
        try:
            data = json.loads(jf.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise ValueError(f"not a readable COCO json ({e})") from None
        if not isinstance(data, dict):
            raise ValueError(f"not a COCO json (top level is a {type(data).__name__}, expected an object)")
        for key in ("images", "annotations"):
            if not isinstance(data.get(key), list):
                raise ValueError(f"no {key!r} list in the COCO json")
        split = jf.stem.replace("person_keypoints_", "")
        root = jf.parent.parent if jf.parent.name == "annotations" else jf.parent
        dirs = [root / split, root / "images" / split, root / "images", root]
        try:
            files = {im["id"]: im["file_name"] for im in data["images"]}
        except (KeyError, TypeError) as e:
            raise ValueError(f"an entry of 'images' lacks 'id' or 'file_name' ({type(e).__name__}: {e})") from None
        items = []
        for ai, ann in enumerate(data["annotations"]):
            try:
                if ann.get("iscrowd", 0):
                    continue
                kp = np.asarray(ann.get("keypoints", []), np.float32)
                if kp.size == 0:  # not a person annotation
                    continue
                if kp.size != 51:
                    raise ValueError(f"{kp.size} keypoint values, expected 51 (17 x [x, y, v])")
                kp = kp.reshape(17, 3)
                x, y, w, h = (float(v) for v in ann["bbox"])
                if not np.isfinite(kp).all() or not np.isfinite([x, y, w, h]).all():
                    raise ValueError("NaN or inf in keypoints or bbox")
            except (KeyError, TypeError, ValueError, AttributeError) as e:
                why = f"no {e}" if isinstance(e, KeyError) else str(e)
                raise ValueError(f"annotation {ai} (id {ann.get('id') if isinstance(ann, dict) else '?'}): "
                                 f"{why}") from None
            if int((kp[:, 2] > 0).sum()) < min_keypoints:
                continue
            if max(w, h) < min_box:
                continue
            fname = files.get(ann["image_id"])
            if fname is None:
                continue
            items.append({"file": fname, "dirs": dirs, "box": (x, y, w, h), "keypoints": kp,
                          "sequence": f"{split}/{fname}"})
        self.items += items  # a bad file contributes nothing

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
        path = it.get("path") or self._path(it)
        try:
            img = read_image(path)
        except OSError as e:
            raise DataReadError(f"{path}: sample {index} of source {self.name!r} cannot be read: {e}") from None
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
