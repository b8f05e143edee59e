"""A keypoint file read as the frames of one video: frame numbers and a tracker's ids per person.

* **OpenPose folder**: one file per frame; the frames are the files sorted by name
  (a file without people is a frame without persons), so frame k is the k-th file.
* **COCO results list / annotations**: the ``image_id`` of a person is its frame.
  Integer ids are frame numbers (frame = id - the smallest id; a missing number is a
  frame without persons); string ids (file names) are frames in sorted order, one
  frame per distinct name. ``track_id`` on every entry of a results list (what
  trackers add; AlphaPose's ``idx`` is read too) gives the persons' tracks.

Errors (a mix of integer and string ids, a ``track_id`` on some entries only, an id
that is neither an integer nor a string) raise
:class:`train.data.keypoint_files.KeypointFileError` naming the file and the entry.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional

import numpy as np

from train.data.keypoint_files import KeypointFileError, Persons, _openpose_image_id

__all__ = ["SequenceFrames", "sequence_frames", "given_track_ids"]

TRACK_KEYS = ("track_id", "idx")  # trackers' names for a person's track in a results list


@dataclass
class SequenceFrames:
    frame: np.ndarray              # (N,) int64 frame number of each person row of the Persons
    labels: List[str]              # (F,) the frame's name (image id), frames 0..F-1
    track: Optional[list] = None   # (N,) a tracker's id per person row (int or str), None when not given

    @property
    def num_frames(self) -> int:
        return len(self.labels)


def _frames_of_ids(persons: Persons):
    ids = persons.image_id
    if all(isinstance(i, int) for i in ids):
        first = min(ids) if ids else 0
        frame = np.asarray([i - first for i in ids], np.int64)
        count = int(frame.max()) + 1 if len(frame) else 0
        return frame, [str(first + k) for k in range(count)]
    if any(isinstance(i, int) for i in ids):
        k = next(k for k, i in enumerate(ids) if isinstance(i, int))
        raise KeypointFileError(f"{persons.source}: entry {k}: image_id {ids[k]!r} is a number but others are "
                                "names; a sequence's frames are all numbers or all names")
    labels = sorted(set(ids))
    rank = {name: k for k, name in enumerate(labels)}
    return np.asarray([rank[i] for i in ids], np.int64), labels


def _frames_of_folder(persons: Persons, folder: Path):
    labels = [_openpose_image_id(f) for f in sorted(folder.glob("*.json"))]
    rank = {name: k for k, name in enumerate(labels)}
    return np.asarray([rank[str(i)] for i in persons.image_id], np.int64), labels


def given_track_ids(path, persons: Persons) -> Optional[list]:
    """The tracker's id of each person row of a COCO results list, or None when the file has none."""
    if persons.format != "coco-results":
        return None
    data = json.loads(Path(path).read_text())  # read_keypoint_file parsed it already: it is a valid list
    key = next((k for k in TRACK_KEYS if any(isinstance(e, dict) and k in e for e in data)), None)
    if key is None:
        return None
    out = []
    for i, e in enumerate(data):
        if key not in e:
            raise KeypointFileError(f"{path}: [{i}].{key}: missing (other entries have one; give every "
                                    f"person a track id or none)")
        v = e[key]
        if isinstance(v, list) and len(v) == 1:  # AlphaPose writes idx as a one-element list at times
            v = v[0]
        if isinstance(v, bool) or not isinstance(v, (int, float, str)) or (
                isinstance(v, float) and not float(v).is_integer()):
            raise KeypointFileError(f"{path}: [{i}].{key}: expected an integer or a string, found {v!r}")
        out.append(int(v) if isinstance(v, float) else v)
    return out


def sequence_frames(path, persons: Persons) -> SequenceFrames:
    """Frame numbers (and a tracker's ids, if given) of every person row read from ``path``."""
    p = Path(path)
    frame, labels = _frames_of_folder(persons, p) if p.is_dir() else _frames_of_ids(persons)
    track = given_track_ids(p, persons)
    if track is not None:
        first = {}
        for i, (f, t) in enumerate(zip(frame.tolist(), track)):
            j = first.setdefault((f, t), i)
            if j != i:
                raise KeypointFileError(f"{path}: [{i}].track_id: {t!r} is also the track of [{j}] in the same "
                                        f"frame ({labels[f]}); a track has one person per frame")
    return SequenceFrames(frame, labels, track)
