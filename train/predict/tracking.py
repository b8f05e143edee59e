"""Persons of a video linked across frames: one track id per detection.

Where the keypoint file gives a tracker's ids, those are the tracks. Otherwise
:func:`link_by_overlap` links detections frame by frame: the detections of a frame
are matched to the tracks alive (seen within ``max_gap`` frames) by maximum total
box overlap (intersection over union), solved exactly by the Hungarian algorithm
(``scipy.optimize.linear_sum_assignment``); a pair overlapping by less than
``iou_threshold`` is no match, and a detection without a match starts a track. A
track is compared through its last box, so a person missing for up to ``max_gap - 1``
frames keeps their track when they reappear near where they were.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Sequence, Tuple

import numpy as np

__all__ = ["TrackerConfig", "box_iou", "link_by_overlap", "tracks_from_ids"]


@dataclass
class TrackerConfig:
    iou_threshold: float = 0.3   # a detection and a track overlapping less are not the same person
    max_gap: int = 10            # frames a track waits for its person (1: only the next frame)


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(M, 4), (N, 4) xywh boxes -> (M, N) intersection over union (0 where both are empty)."""
    a, b = np.asarray(a, np.float64)[:, None], np.asarray(b, np.float64)[None]
    w = np.clip(np.minimum(a[..., 0] + a[..., 2], b[..., 0] + b[..., 2]) - np.maximum(a[..., 0], b[..., 0]), 0, None)
    h = np.clip(np.minimum(a[..., 1] + a[..., 3], b[..., 1] + b[..., 3]) - np.maximum(a[..., 1], b[..., 1]), 0, None)
    inter = w * h
    union = a[..., 2] * a[..., 3] + b[..., 2] * b[..., 3] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def link_by_overlap(frame: np.ndarray, boxes: np.ndarray, cfg: TrackerConfig = TrackerConfig()) -> np.ndarray:
    """Track ids (N,) int64, numbered 0.. in order of first appearance.

    frame (N,) int frame numbers of the detections (any order), boxes (N, 4) xywh pixels.
    """
    from scipy.optimize import linear_sum_assignment

    if not 0.0 <= cfg.iou_threshold <= 1.0 or cfg.max_gap < 1:
        raise ValueError(f"tracker: iou_threshold must be in [0, 1] and max_gap >= 1, "
                         f"got {cfg.iou_threshold} and {cfg.max_gap}")
    frame = np.asarray(frame, np.int64)
    boxes = np.asarray(boxes, np.float64)
    out = np.full(len(frame), -1, np.int64)
    last: Dict[int, Tuple[int, np.ndarray]] = {}  # live track -> (frame last seen, box there)
    count = 0
    order = np.argsort(frame, kind="stable")
    frames, starts = np.unique(frame[order], return_index=True)
    for f, rows in zip(frames, np.split(order, starts[1:])):
        last = {t: v for t, v in last.items() if f - v[0] <= cfg.max_gap}  # the others have ended
        alive = list(last)
        matched = {}
        if alive:
            iou = box_iou(boxes[rows], np.stack([last[t][1] for t in alive]))
            r, c = linear_sum_assignment(-iou)
            matched = {int(i): alive[j] for i, j in zip(r, c) if iou[i, j] >= cfg.iou_threshold and iou[i, j] > 0}
        for i, row in enumerate(rows):
            t = matched.get(i)
            if t is None:
                t, count = count, count + 1
            last[t] = (int(f), boxes[row])
            out[row] = t
    return out


def tracks_from_ids(frame: np.ndarray, ids: Sequence) -> np.ndarray:
    """A tracker's ids (N,) (ints or strings) -> track ids (N,) int64 numbered 0.. in order of first appearance.

    Raises ValueError when one id appears twice in a frame (a tracker never does that).
    """
    frame = np.asarray(frame, np.int64)
    number = {}
    out = np.empty(len(frame), np.int64)
    seen = set()
    for i in np.argsort(frame, kind="stable"):
        key = ids[i]
        if (int(frame[i]), key) in seen:
            raise ValueError(f"track id {key!r} appears twice in frame {int(frame[i])}")
        seen.add((int(frame[i]), key))
        out[i] = number.setdefault(key, len(number))
    return out
