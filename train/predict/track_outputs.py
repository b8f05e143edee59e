"""``predict --sequence``: the predictions of a video's frames linked into tracks and written as motion files.

For every prediction row: its frame (:mod:`train.predict.sequence`) and track (the file's
tracker ids, else :func:`train.predict.tracking.link_by_overlap`); per track a motion
(:mod:`train.predict.track_motion`, optionally smoothed) written as ``tracks/<track>_poses.npz``
(AMASS) and, when asked, ``tracks/<track>.bvh`` (:mod:`train.predict.motion_export`);
``tracks/tracks.json`` lists every track's frames and prediction rows.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Tuple

import numpy as np

from synth.atomic_io import write_atomic
from train.predict.motion_export import write_amass, write_bvh
from train.predict.outputs import file_label, persons_rows
from train.predict.sequence import SequenceFrames
from train.predict.track_motion import TrackConfig, TrackMotion, track_motions
from train.predict.tracking import TrackerConfig, link_by_overlap, tracks_from_ids

__all__ = ["SequenceConfig", "prediction_frames", "prediction_tracks", "write_tracks"]


@dataclass
class SequenceConfig:
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    motion: TrackConfig = field(default_factory=TrackConfig)
    bvh: bool = False


def prediction_frames(preds, persons, frames: SequenceFrames) -> Tuple[np.ndarray, list]:
    """(frame (N,) int64, the tracker's id per prediction or None) of the prediction rows."""
    rows = persons_rows(preds, persons)
    given = None if frames.track is None else [frames.track[r] for r in rows]
    return frames.frame[rows], given


def prediction_tracks(preds, frame: np.ndarray, given, cfg: TrackerConfig) -> Tuple[np.ndarray, List[str]]:
    """(track (N,) int64 numbered 0.., a file label per track)."""
    if given is not None:
        track = tracks_from_ids(frame, given)
        names = {}
        for t, g in zip(track.tolist(), given):
            names.setdefault(t, f"track_{file_label(g)}")
        return track, [names[t] for t in range(len(names))]
    track = link_by_overlap(frame, np.asarray(preds.bbox, np.float64), cfg)
    return track, [f"track_{t:02d}" for t in range(int(track.max()) + 1 if len(track) else 0)]


def write_tracks(preds, persons, frames: SequenceFrames, body, out_dir, cfg: SequenceConfig = SequenceConfig()
                 ) -> List[TrackMotion]:
    """Write the tracks of a sequence's predictions under ``out_dir``; returns their motions.

    body: the ``smpl_layer.BodyModel`` the poses and betas are of (rest joints for the
    files' skeleton and translation).
    """
    out = Path(out_dir)
    frame, given = prediction_frames(preds, persons, frames)
    track, labels = prediction_tracks(preds, frame, given, cfg.tracker)
    motions = track_motions(preds, frame, track, labels, cfg.motion)
    summary = []
    for m in motions:
        write_amass(out / f"{m.name}_poses.npz", m, body.rest_pelvis())
        files = [f"{m.name}_poses.npz"]
        if cfg.bvh:
            write_bvh(out / f"{m.name}.bvh", m, body.rest_joints(m.shape[None])[0])
            files.append(f"{m.name}.bvh")
        summary.append({"track": m.name, "files": files, "first_frame": int(m.frames[0]),
                        "num_frames": int(len(m.frames)), "filled_frames": int((~m.observed).sum()),
                        "frame_labels": [frames.labels[f] for f in m.frames.tolist()],
                        "prediction_rows": m.rows.tolist()})
    write_atomic(out / "tracks.json", json.dumps({
        "fps": cfg.motion.fps, "focal_px": cfg.motion.focal_px,
        "smoothing": None if cfg.motion.smooth is None else vars(cfg.motion.smooth),
        "tracker": "given track ids" if given is not None else vars(cfg.tracker),
        "tracks": summary}, indent=1) + "\n")
    return motions
