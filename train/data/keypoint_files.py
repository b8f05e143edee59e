"""Users' 2D keypoint files -> persons with COCO-17 keypoints in image pixels.

The layouts read (``read_keypoint_file`` tells them apart by content, see
:data:`LAYOUTS`):

* **COCO annotations** (``person_keypoints_*.json``): ``images`` (``id``,
  ``file_name``) and ``annotations`` with ``image_id``, ``keypoints`` [x, y, v] x 17,
  ``bbox`` [x, y, w, h]; v = 0 is "not labelled", v = 1 / 2 labelled (confidence 1);
  ``iscrowd`` annotations are left out.  **COCO-WholeBody annotations** are the same
  with the feet, face and hands in ``foot_kpts``, ``face_kpts``, ``lefthand_kpts``,
  ``righthand_kpts`` (not used: the body is in ``keypoints``);
* **COCO results** (MMPose 0.x, RTMPose, ViTPose): a list of ``{image_id,
  keypoints [x, y, score] x K, score, bbox?}``; K = 17, or 133 (**COCO-WholeBody
  results**: the 17 body keypoints first); without a ``bbox`` the box is the keypoints' own;
* **AlphaPose results**: the same list with ``box`` [x, y, w, h] and ``idx`` (the
  track) and K = 17 (COCO) or 26 (Halpe-26: the 17 COCO keypoints first, then head,
  neck, hip, toes and heels), 133 or 136 (Halpe wholebody, body first);
* **MMPose 1.x inferencer** JSON (``pred_out_dir``): per image a list of instances
  ``{keypoints [[x, y]] x K, keypoint_scores [K], bbox [[x1, y1, x2, y2]], bbox_score}``
  (the image id is the file name without ``.json``), per video a list of
  ``{frame_id, instances}`` (the image id is the frame id); K = 17, 26 or 133, body first;
* **OpenPose** per-image JSON (``<image>_keypoints.json``, one file or a folder of
  them): ``people[i].pose_keypoints_2d`` [x, y, c] x 25 (BODY_25) or x 18 (the COCO
  model), mapped to COCO-17; the image id is the file name without
  ``_keypoints.json``.  OpenPose's hips sit lower than COCO's: the mapping is by
  name, not a refit.  A folder may hold MMPose per-image files instead.

A keypoint is **missing** when its confidence is 0 (its x, y are ignored, even
(0, 0)) or below ``keypoint_threshold``.  :func:`select_persons` keeps persons with
at least ``min_keypoints`` labelled keypoints (and a person score of at least
``min_score``) and counts the others by reason.  A malformed file raises
:class:`KeypointFileError` naming the file and the field; a file of none of these
layouts raises it with one line listing them.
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
from .image_folder import IMAGE_SUFFIXES

__all__ = ["KeypointFileError", "Persons", "Selection", "read_keypoint_file", "select_persons",
           "image_id_array", "BODY25_TO_COCO17", "OPENPOSE18_TO_COCO17", "NUM_COCO", "LAYOUTS"]

NUM_COCO = 17
#: COCO-17 keypoint i comes from OpenPose BODY_25 keypoint BODY25_TO_COCO17[i]
BODY25_TO_COCO17 = [0, 16, 15, 18, 17, 5, 2, 6, 3, 7, 4, 12, 9, 13, 10, 14, 11]
#: ... and from the 18 keypoints of OpenPose's COCO model (1 is its neck)
OPENPOSE18_TO_COCO17 = [0, 15, 14, 17, 16, 5, 2, 6, 3, 7, 4, 11, 8, 12, 9, 13, 10]
_OPENPOSE = {25: ("BODY_25", BODY25_TO_COCO17), 18: ("COCO-18", OPENPOSE18_TO_COCO17)}
#: keypoint counts whose first 17 are COCO-17's, in COCO order: COCO, Halpe-26, COCO-WholeBody, Halpe-136
BODY_FIRST = {17: "COCO-17", 26: "Halpe-26", 133: "COCO-WholeBody", 136: "Halpe-136"}
_BODY_FIRST_TEXT = ", ".join(f"{3 * k}" + (" numbers" if k == 17 else "") + f" ({n}: {k} x [x, y, score])"
                             for k, n in BODY_FIRST.items())
#: what ``read_keypoint_file`` reads, as the one line a file of none of them is told
LAYOUTS = ("COCO annotations (also COCO-WholeBody), COCO / COCO-WholeBody results lists, AlphaPose results "
           "(COCO-17, Halpe-26), MMPose 1.x inferencer JSON (per image or per video), OpenPose JSON (file or "
           "folder)")

ImageId = Union[int, str]


class KeypointFileError(ValueError):
    """A keypoint file that cannot be read; the message names the file and the field."""


@dataclass
class Persons:
    """Every person of a keypoint file, in file order (N of them)."""

    source: str                       # the file or folder read
    format: str                       # coco-annotations | coco-wholebody-annotations | coco-results |
    #                                   coco-wholebody-results | alphapose | mmpose | mmpose-video | openpose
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


def _coco_keypoints(value, path, where, counts=(NUM_COCO,)) -> np.ndarray:
    """(17, 3) from [x, y, v] x K, K one of ``counts`` (the body's 17 first)."""
    n = len(value) // 3 if isinstance(value, list) else -1
    if n not in counts or len(value) != 3 * n:
        if counts == (NUM_COCO,):
            _numbers(value, path, where, 3 * NUM_COCO, "numbers (17 x [x, y, v])")
        found = len(value) if isinstance(value, list) else type(value).__name__
        _fail(path, where, f"expected {_BODY_FIRST_TEXT}; found {found}")
    kp = _numbers(value, path, where).reshape(n, 3)[:NUM_COCO]
    if (kp[:, 2] < 0).any():
        _fail(path, where, "negative visibility / score")
    return kp


def _score(entry, key, path, where, default=1.0) -> float:
    v = entry.get(key, default)
    if isinstance(v, list) and len(v) == 1:  # MMPose writes some scalars as one-element lists
        v = v[0]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        _fail(path, f"{where}.{key}", f"expected a finite number, found {v!r}")
    return float(v)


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
    wholebody = any(isinstance(a, dict) and "foot_kpts" in a for a in anns)
    b = _Builder(path, "coco-wholebody-annotations" if wholebody else "coco-annotations")
    for i, a in enumerate(anns):
        iid, kp, box = _coco_entry(a, path, f"annotations[{i}]")
        kp[:, 2] = (kp[:, 2] > 0).astype(np.float64)  # v = 1 (occluded) and 2 (visible) are both labelled
        b.add(iid, kp, box, 1.0, files.get(iid, ""), crowd=bool(a.get("iscrowd", 0)))
    return b.build()


def _coco_entry(entry, path, where, counts=(NUM_COCO,)):
    """(image id, (17, 3) keypoints, box or None) of one annotation / result object.

    The box is ``bbox`` (COCO) or ``box`` (AlphaPose), both [x, y, w, h]."""
    if not isinstance(entry, dict):
        _fail(path, where, "expected an object {image_id, keypoints, bbox, ...}")
    for key in ("image_id", "keypoints"):
        if key not in entry:
            _fail(path, f"{where}.{key}", "missing")
    iid = _image_id(entry["image_id"], path, f"{where}.image_id")
    kp = _coco_keypoints(entry["keypoints"], path, f"{where}.keypoints", counts)
    key = "bbox" if entry.get("bbox") is not None else "box"
    box = _bbox(entry[key], path, f"{where}.{key}") if entry.get(key) is not None else None
    return iid, kp, box


def _results_format(data: list) -> str:
    first = data[0] if data and isinstance(data[0], dict) else {}
    if "box" in first or "idx" in first:
        return "alphapose"
    kp = first.get("keypoints")
    return "coco-wholebody-results" if isinstance(kp, list) and len(kp) == 3 * 133 else "coco-results"


def _read_coco_results(data: list, path) -> Persons:
    """COCO, COCO-WholeBody and AlphaPose results lists (one reader: they differ only in K and the box key)."""
    b = _Builder(path, _results_format(data))
    for i, r in enumerate(data):
        iid, kp, box = _coco_entry(r, path, f"[{i}]", tuple(BODY_FIRST))
        # AlphaPose's image ids are the images' file names
        named = isinstance(iid, str) and Path(iid).suffix.lower() in IMAGE_SUFFIXES
        b.add(iid, kp, box, _score(r, "score", path, f"[{i}]"), iid if named else "")
    return b.build()


# --- MMPose 1.x inferencer ------------------------------------------------------------------------
def _xyxy(value, path, where) -> np.ndarray:
    """MMPose's ``bbox`` ([[x1, y1, x2, y2]], or the inner list alone) as [x, y, w, h]."""
    if isinstance(value, list) and len(value) == 1 and isinstance(value[0], list):
        value = value[0]
    b = _numbers(value, path, where, 4, "numbers [[x1, y1, x2, y2]]")
    if b[2] < b[0] or b[3] < b[1]:
        _fail(path, where, f"x2 < x1 or y2 < y1 in {b.tolist()}")
    return np.array([b[0], b[1], b[2] - b[0], b[3] - b[1]])


def _mmpose_instance(inst, path, where):
    """((17, 3) keypoints, box or None, score) of one MMPose 1.x instance."""
    if not isinstance(inst, dict):
        _fail(path, where, "expected an object {keypoints, keypoint_scores, bbox, bbox_score}")
    for key in ("keypoints", "keypoint_scores"):
        if key not in inst:
            _fail(path, f"{where}.{key}", "missing")
    xy, sc = inst["keypoints"], inst["keypoint_scores"]
    if not isinstance(xy, list) or len(xy) not in BODY_FIRST:
        found = len(xy) if isinstance(xy, list) else type(xy).__name__
        _fail(path, f"{where}.keypoints", f"expected K x [x, y] with K in {sorted(BODY_FIRST)}, found {found}")
    pts = np.stack([_numbers(v, path, f"{where}.keypoints[{k}]", 2, "numbers [x, y]")
                    for k, v in enumerate(xy[:NUM_COCO])])
    scores = _numbers(sc, path, f"{where}.keypoint_scores", len(xy), "scores (one per keypoint)")[:NUM_COCO]
    if (scores < 0).any():
        _fail(path, f"{where}.keypoint_scores", "negative score")
    box = _xyxy(inst["bbox"], path, f"{where}.bbox") if inst.get("bbox") is not None else None
    score = _score(inst, "bbox_score", path, where) if "bbox_score" in inst else float(scores.mean())
    return np.concatenate([pts, scores[:, None]], 1), box, score


def _mmpose_image(data: list, path, image_id, b: "_Builder"):
    for i, inst in enumerate(data):
        kp, box, score = _mmpose_instance(inst, path, f"[{i}]")
        b.add(image_id, kp, box, score, image_id)


def _read_mmpose_video(data: list, path) -> Persons:
    b = _Builder(path, "mmpose-video")
    for i, frame in enumerate(data):
        if not isinstance(frame, dict) or "instances" not in frame or not isinstance(frame["instances"], list):
            _fail(path, f"[{i}].instances", "missing or not a list (expected {frame_id, instances})")
        fid = _image_id(frame.get("frame_id", i), path, f"[{i}].frame_id")
        for k, inst in enumerate(frame["instances"]):
            kp, box, score = _mmpose_instance(inst, path, f"[{i}].instances[{k}]")
            b.add(fid, kp, box, score)
    return b.build()


def _list_layout(data: list) -> str:
    """Which list layout, from its first entry: 'mmpose-video', 'mmpose', 'results' or '' (none)."""
    if not data:
        return "results"
    first = data[0]
    if not isinstance(first, dict):
        return ""
    if "instances" in first:
        return "mmpose-video"
    kp = first.get("keypoints")
    if "keypoint_scores" in first or (isinstance(kp, list) and kp and isinstance(kp[0], list)):
        return "mmpose"
    if "keypoints" in first or "image_id" in first:
        return "results"
    return ""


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


def _read_folder(folder: Path) -> Persons:
    """A folder of per-image files: OpenPose's or MMPose 1.x's (told apart by the first file)."""
    files = sorted(folder.glob("*.json"))
    if not files:
        raise KeypointFileError(f"{folder}: a folder without OpenPose or MMPose per-image *.json files")
    first = _load_json(files[0])
    mmpose = isinstance(first, list)
    b = _Builder(folder, "mmpose" if mmpose else "openpose")
    for f in files:
        data = _load_json(f)
        if mmpose:
            if not isinstance(data, list) or (data and _list_layout(data) != "mmpose"):
                _fail(f, "", "not an MMPose per-image file (a list of {keypoints [[x, y]], keypoint_scores})")
            _mmpose_image(data, f, f.stem, b)
        else:
            if not isinstance(data, dict) or "people" not in data:
                _fail(f, "people", "missing (not an OpenPose per-image file)")
            _openpose_people(data, f, _openpose_image_id(f), b)
    return b.build()


def read_keypoint_file(path) -> Persons:
    """Read any of the :data:`LAYOUTS` (a folder: OpenPose or MMPose per-image files)."""
    p = Path(path)
    if p.is_dir():
        return _read_folder(p)
    if not p.exists():
        raise KeypointFileError(f"{p}: no such file")
    data = _load_json(p)
    layout = _list_layout(data) if isinstance(data, list) else ""
    if layout == "results":
        return _read_coco_results(data, p)
    if layout == "mmpose-video":
        return _read_mmpose_video(data, p)
    if layout == "mmpose":
        b = _Builder(p, "mmpose")
        _mmpose_image(data, p, p.stem, b)
        return b.build()
    if isinstance(data, dict) and "annotations" in data:
        return _read_coco_annotations(data, p)
    if isinstance(data, dict) and "people" in data:
        b = _Builder(p, "openpose")
        _openpose_people(data, p, _openpose_image_id(p), b)
        return b.build()
    raise KeypointFileError(f"{p}: not a keypoint file layout that is read; those are: {LAYOUTS}")


# --- which persons to predict ---------------------------------------------------------------------
@dataclass
class Selection:
    """The persons kept from a :class:`Persons` and why the others were not."""

    index: np.ndarray                 # (M,) rows of the Persons kept
    labelled: np.ndarray              # (M, 17) bool: keypoints used
    bbox: np.ndarray                  # (M, 4) xywh: the keypoints' box (or with box_from "file" the file's)
    skipped: Dict[str, int] = field(default_factory=dict)   # reason -> count
    skipped_rows: List[Tuple[int, str]] = field(default_factory=list)  # (row, reason)

    @property
    def num_skipped(self) -> int:
        return int(sum(self.skipped.values()))


def select_persons(persons: Persons, min_keypoints: int = 6, keypoint_threshold: float = 0.3,
                   min_score: float = 0.0, box_from: str = "keypoints") -> Selection:
    """Persons to predict: >= ``min_keypoints`` keypoints with confidence > 0 and >= the threshold.

    ``box_from`` "keypoints" (the default, chosen by benchmarks/bench_box_from.py): the labelled
    keypoints' tight box; "file": the file's box where it has one, else the keypoints'.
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
