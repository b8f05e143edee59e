"""Users' 2D keypoint files -> persons with COCO-17 keypoints in image pixels.

Three layouts are read (``read_keypoint_file`` tells them apart by content):

* **COCO annotations** (``person_keypoints_*.json``): ``images`` (``id``,
  ``file_name``) and ``annotations`` with ``image_id``, ``keypoints`` [x, y, v] x 17,
  ``bbox`` [x, y, w, h]; v = 0 is "not labelled", v = 1 / 2 labelled (confidence 1);
  ``iscrowd`` annotations are left out;
* **COCO results** (what MMPose, RTMPose, ViTPose write): a list of ``{image_id,
  keypoints [x, y, score] x 17, score, bbox?}``; without a ``bbox`` the box is the
  keypoints' own;
* **OpenPose** per-image JSON (``<image>_keypoints.json``, one file or a folder of
  them): ``people[i].pose_keypoints_2d`` [x, y, c] x 25 (BODY_25) or x 18 (the COCO
  model), mapped to COCO-17; the image id is the file name without
  ``_keypoints.json``.  OpenPose's hips sit lower than COCO's: the mapping is by
  name, not a refit.

A keypoint is **missing** when its confidence is 0 (its x, y are ignored, even
(0, 0)) or below ``keypoint_threshold``.  :func:`select_persons` keeps persons with
at least ``min_keypoints`` labelled keypoints (and a person score of at least
``min_score``) and counts the others by reason.  A malformed file raises
:class:`KeypointFileError` naming the file and the field.
"""
from __future__ import annotations

import json
import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Sequence, Tuple, Union

import numpy as np

from .crop import box_from_keypoints

__all__ = ["KeypointFileError", "Persons", "Selection", "read_keypoint_file", "select_persons",
           "image_id_array", "BODY25_TO_COCO17", "OPENPOSE18_TO_COCO17", "NUM_COCO"]

NUM_COCO = 17
#: COCO-17 keypoint i comes from OpenPose BODY_25 keypoint BODY25_TO_COCO17[i]
BODY25_TO_COCO17 = [0, 16, 15, 18, 17, 5, 2, 6, 3, 7, 4, 12, 9, 13, 10, 14, 11]
#: ... and from the 18 keypoints of OpenPose's COCO model (1 is its neck)
OPENPOSE18_TO_COCO17 = [0, 15, 14, 17, 16, 5, 2, 6, 3, 7, 4, 11, 8, 12, 9, 13, 10]
_OPENPOSE = {25: ("BODY_25", BODY25_TO_COCO17), 18: ("COCO-18", OPENPOSE18_TO_COCO17)}

ImageId = Union[int, str]


class KeypointFileError(ValueError):
    """A keypoint file that cannot be read; the message names the file and the field."""


@dataclass
class Persons:
    """Every person of a keypoint file, in file order (N of them)."""

    source: str                       # the file or folder read
    format: str                       # coco-annotations | coco-results | openpose
    image_id: List[ImageId]           # (N,)
    person: np.ndarray                # (N,) int: index of the person among its image's persons in the file
    keypoints: np.ndarray             # (N, 17, 3) float64: x, y image pixels, confidence (0 = missing)
    bbox: np.ndarray                  # (N, 4) float64 xywh pixels; NaN where the file gives none
    score: np.ndarray                 # (N,) person score (1 where the file gives none)
    image_file: List[str]             # (N,) the image's file name where the file says it, else ""
    crowd: np.ndarray = None          # (N,) bool: COCO crowd annotations (never predicted)

    def __post_init__(self):
        if self.crowd is None:
            self.crowd = np.zeros(len(self.image_id), bool)

    def __len__(self):
        return len(self.image_id)


# --- parsing helpers ---------------------------------------------------------------------------
def _fail(path, where, msg):
    raise KeypointFileError(f"{path}: {where}: {msg}" if where else f"{path}: {msg}")


def _numbers(value, path, where, n=None, what="numbers") -> np.ndarray:
    if not isinstance(value, (list, tuple)):
        _fail(path, where, f"expected a list of {what}, found {type(value).__name__}")
    if n is not None and len(value) != n:
        _fail(path, where, f"expected {n} {what}, found {len(value)}")
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            _fail(path, f"{where}[{i}]", f"expected a finite number, found {v!r}")
    return np.asarray(value, np.float64)


def _image_id(value, path, where) -> ImageId:
    if isinstance(value, bool) or not isinstance(value, (int, str)):
        _fail(path, where, f"expected an integer or a string, found {value!r}")
    return value


def _coco_keypoints(value, path, where) -> np.ndarray:
    kp = _numbers(value, path, where, 3 * NUM_COCO, "numbers (17 x [x, y, v])").reshape(NUM_COCO, 3)
    if (kp[:, 2] < 0).any():
        _fail(path, where, "negative visibility / score")
    return kp


def _bbox(value, path, where) -> np.ndarray:
    b = _numbers(value, path, where, 4, "numbers [x, y, w, h]")
    if b[2] < 0 or b[3] < 0:
        _fail(path, where, f"negative width or height {b[2:].tolist()}")
    return b


def _load_json(path: Path):
    try:
        return json.loads(path.read_text())
    except OSError as e:
        raise KeypointFileError(f"{path}: cannot read ({e.strerror or e})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise KeypointFileError(f"{path}: not valid JSON ({e})") from None


class _Builder:
    def __init__(self, source, fmt):
        self.source, self.format = str(source), fmt
        self.rows: Dict[str, list] = {k: [] for k in ("image_id", "keypoints", "bbox", "score", "image_file",
                                                       "crowd")}
        self.per_image: Counter = Counter()
        self.person: List[int] = []

    def add(self, image_id, keypoints, bbox=None, score=1.0, image_file="", crowd=False):
        r = self.rows
        r["image_id"].append(image_id)
        r["keypoints"].append(keypoints)
        r["bbox"].append(np.full(4, np.nan) if bbox is None else bbox)
        r["score"].append(float(score))
        r["image_file"].append(image_file)
        r["crowd"].append(bool(crowd))
        self.person.append(self.per_image[image_id])
        self.per_image[image_id] += 1

    def build(self) -> Persons:
        r = self.rows
        n = len(r["image_id"])
        return Persons(
            self.source, self.format, list(r["image_id"]), np.asarray(self.person, np.int64),
            np.asarray(r["keypoints"], np.float64).reshape(n, NUM_COCO, 3),
            np.asarray(r["bbox"], np.float64).reshape(n, 4), np.asarray(r["score"], np.float64),
            list(r["image_file"]), np.asarray(r["crowd"], bool))


# --- the three layouts ---------------------------------------------------------------------------
def _read_coco_annotations(data: dict, path) -> Persons:
    images = data.get("images", [])
    if not isinstance(images, list):
        _fail(path, "images", "expected a list")
    files = {}
    for i, im in enumerate(images):
        if not isinstance(im, dict) or "id" not in im:
            _fail(path, f"images[{i}]", "expected an object with 'id' and 'file_name'")
        files[_image_id(im["id"], path, f"images[{i}].id")] = str(im.get("file_name", ""))
    anns = data["annotations"]
    if not isinstance(anns, list):
        _fail(path, "annotations", "expected a list")
    b = _Builder(path, "coco-annotations")
    for i, a in enumerate(anns):
        iid, kp, box = _coco_entry(a, path, f"annotations[{i}]")
        kp[:, 2] = (kp[:, 2] > 0).astype(np.float64)  # v = 1 (occluded) and 2 (visible) are both labelled
        b.add(iid, kp, box, 1.0, files.get(iid, ""), crowd=bool(a.get("iscrowd", 0)))
    return b.build()


def _coco_entry(entry, path, where):
    """(image id, (17, 3) keypoints, box or None) of one annotation / result object."""
    if not isinstance(entry, dict):
        _fail(path, where, "expected an object {image_id, keypoints, bbox, ...}")
    for key in ("image_id", "keypoints"):
        if key not in entry:
            _fail(path, f"{where}.{key}", "missing")
    iid = _image_id(entry["image_id"], path, f"{where}.image_id")
    kp = _coco_keypoints(entry["keypoints"], path, f"{where}.keypoints")
    box = _bbox(entry["bbox"], path, f"{where}.bbox") if entry.get("bbox") is not None else None
    return iid, kp, box


def _read_coco_results(data: list, path) -> Persons:
    b = _Builder(path, "coco-results")
    for i, r in enumerate(data):
        iid, kp, box = _coco_entry(r, path, f"[{i}]")
        score = r.get("score", 1.0)
        if isinstance(score, bool) or not isinstance(score, (int, float)) or not math.isfinite(score):
            _fail(path, f"[{i}].score", f"expected a finite number, found {score!r}")
        b.add(iid, kp, box, float(score))
    return b.build()


def _openpose_people(data: dict, path, image_id, b: _Builder):
    people = data["people"]
    if not isinstance(people, list):
        _fail(path, "people", "expected a list")
    for i, p in enumerate(people):
        where = f"people[{i}].pose_keypoints_2d"
        if not isinstance(p, dict) or "pose_keypoints_2d" not in p:
            _fail(path, where, "missing")
        raw = p["pose_keypoints_2d"]
        n = len(raw) // 3 if isinstance(raw, list) else -1
        if n not in _OPENPOSE or len(raw) != 3 * n:
            found = len(raw) if isinstance(raw, list) else type(raw).__name__
            _fail(path, where, f"expected 75 numbers (BODY_25: 25 x [x, y, c]) or 54 (COCO-18), found {found}")
        kp = _numbers(raw, path, where).reshape(n, 3)[_OPENPOSE[n][1]]
        if (kp[:, 2] < 0).any():
            _fail(path, where, "negative confidence")
        b.add(image_id, kp, None, 1.0, image_id)


def _openpose_image_id(path: Path) -> str:
    stem = path.name[:-len(".json")] if path.name.endswith(".json") else path.stem
    return stem[:-len("_keypoints")] if stem.endswith("_keypoints") else stem


def _read_openpose_folder(folder: Path) -> Persons:
    files = sorted(folder.glob("*.json"))
    if not files:
        raise KeypointFileError(f"{folder}: a folder without OpenPose *.json files")
    b = _Builder(folder, "openpose")
    for f in files:
        data = _load_json(f)
        if not isinstance(data, dict) or "people" not in data:
            _fail(f, "people", "missing (not an OpenPose per-image file)")
        _openpose_people(data, f, _openpose_image_id(f), b)
    return b.build()


def read_keypoint_file(path) -> Persons:
    """Read any of the three layouts (a folder: OpenPose per-image files)."""
    p = Path(path)
    if p.is_dir():
        return _read_openpose_folder(p)
    if not p.exists():
        raise KeypointFileError(f"{p}: no such file")
    data = _load_json(p)
    if isinstance(data, list):
        return _read_coco_results(data, p)
    if isinstance(data, dict) and "annotations" in data:
        return _read_coco_annotations(data, p)
    if isinstance(data, dict) and "people" in data:
        b = _Builder(p, "openpose")
        _openpose_people(data, p, _openpose_image_id(p), b)
        return b.build()
    raise KeypointFileError(f"{p}: not a COCO annotation file (no 'annotations'), a COCO results list "
                            "or an OpenPose file (no 'people')")


# --- which persons to predict ---------------------------------------------------------------------
@dataclass
class Selection:
    """The persons kept from a :class:`Persons` and why the others were not."""

    index: np.ndarray                 # (M,) rows of the Persons kept
    labelled: np.ndarray              # (M, 17) bool: keypoints used
    bbox: np.ndarray                  # (M, 4) xywh: the file's box, else the keypoints' box
    skipped: Dict[str, int] = field(default_factory=dict)   # reason -> count
    skipped_rows: List[Tuple[int, str]] = field(default_factory=list)  # (row, reason)

    @property
    def num_skipped(self) -> int:
        return int(sum(self.skipped.values()))


def select_persons(persons: Persons, min_keypoints: int = 6, keypoint_threshold: float = 0.3,
                   min_score: float = 0.0, box_from: str = "file") -> Selection:
    """Persons to predict: >= ``min_keypoints`` keypoints with confidence > 0 and >= the threshold.

    ``box_from`` "file": the file's box where it has one, else the labelled keypoints'
    tight box; "keypoints": always the keypoints' box.
    """
    if box_from not in ("file", "keypoints"):
        raise ValueError(f"box_from must be 'file' or 'keypoints', got {box_from!r}")
    conf = persons.keypoints[..., 2]
    labelled = (conf > 0) & (conf >= keypoint_threshold)
    kp_box = box_from_keypoints(persons.keypoints[..., :2], labelled)
    box = persons.bbox.copy()
    use_kp = np.isnan(box).any(1) | (box_from == "keypoints")
    box[use_kp] = kp_box[use_kp]
    keep, skipped_rows = [], []
    reasons = Counter()
    n_lab = labelled.sum(1)
    for i in range(len(persons)):
        if persons.crowd[i]:
            why = "crowd annotation"
        elif n_lab[i] < min_keypoints:
            why = f"fewer than {min_keypoints} keypoints"
        elif persons.score[i] < min_score:
            why = f"score below {min_score:g}"
        elif not np.isfinite(box[i]).all() or max(box[i, 2], box[i, 3]) <= 0:
            why = "empty box"
        else:
            keep.append(i)
            continue
        reasons[why] += 1
        skipped_rows.append((i, why))
    idx = np.asarray(keep, np.int64)
    return Selection(idx, labelled[idx], box[idx], dict(reasons), skipped_rows)


def image_id_array(ids: Sequence[ImageId]) -> np.ndarray:
    """int64 when every id is an integer, else unicode strings."""
    if all(isinstance(i, int) for i in ids):
        return np.asarray(list(ids), np.int64)
    return np.asarray([str(i) for i in ids], dtype=np.str_)
