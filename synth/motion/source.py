"""The motion-source interface: what the generator needs from a dataset of sequences.

A source lists its sequences (deterministic order, cheap metadata) and loads the
frames the sample plan asks for as SMPL body parameters in a y-up world. Adding a
source (BVH, another dataset) means implementing ``sequences``, ``load`` and
optionally ``skipped`` — see ``synth.motion.amass`` and ``synth.motion.procedural``.
"""
import math
from dataclasses import dataclass, field
from typing import List, Optional, Sequence, Tuple, Union

import numpy as np


@dataclass
class SequenceInfo:
    name: str                     # stable id, e.g. "CMU/01/01_01_poses.npz" or "procedural/walk/00012"
    num_frames: int               # native frames
    fps: float                    # native frame rate (may be non-integer)
    gender: str = "neutral"       # neutral | male | female
    meta: dict = field(default_factory=dict)


@dataclass
class Skipped:
    path: str
    reason: str


@dataclass
class Motion:
    """Frames of one sequence in SMPL conventions, y-up world."""
    pose: np.ndarray                  # (n, 72) float32 axis-angle, root first
    trans: np.ndarray                 # (n, 3) float32
    betas: Optional[np.ndarray]       # (S,) float32 shape stored with the sequence, or None
    gender: str = "neutral"


class MotionSource:
    """Base class of motion sources."""

    kind = "base"

    def sequences(self) -> List[SequenceInfo]:
        raise NotImplementedError

    def load(self, index: int, frames: np.ndarray) -> Motion:
        """Frames ``frames`` (native indices) of sequence ``index`` of ``sequences()``."""
        raise NotImplementedError

    def load_many(self, requests: Sequence[Tuple[int, np.ndarray]]) -> List[Motion]:
        """[(index, frames (n,) native indices), ...] -> [Motion, ...]; sources override it to batch the work."""
        return [self.load(i, f) for i, f in requests]

    def skipped(self) -> List[Skipped]:
        return []

    def frame_numbers(self, index: int, frames: np.ndarray) -> np.ndarray:
        """The shards' ``frame_index`` of native frames ``frames``: the file's own frame numbers
        (sources whose native frames skip some of the file's, like BVH's T-pose frame, override it)."""
        return np.asarray(frames)

    def fingerprint(self) -> dict:
        """What identifies the source's content (hashed into the plan); names and lengths by default."""
        return {"kind": self.kind}


def subsample_count(num_frames: int, native_fps: float, fps: float) -> int:
    """Number of samples of a sequence subsampled by time to ``fps``.

    Sample k is at time k / fps and takes the nearest native frame round(k f / fps);
    it exists while that frame does, i.e. k f / fps < n - 1/2. Robust to rates like
    120.00004: a 2 s sequence of 241 frames gives 21 samples, not 20. A target rate at
    or above the native one keeps every frame (no duplicates).
    """
    if num_frames <= 0:
        return 0
    if fps >= native_fps:
        return int(num_frames)
    return int(math.ceil((num_frames - 0.5) * fps / native_fps))


def subsample_frames(k: np.ndarray, native_fps: Union[float, np.ndarray], fps: float,
                     num_frames: Union[int, np.ndarray]) -> np.ndarray:
    """Native frame indices (int64, k's shape broadcast with the others') of samples ``k`` (n,) under
    ``subsample_count``'s rule (arrays broadcast)."""
    k = np.asarray(k, np.int64)
    native_fps = np.asarray(native_fps, np.float64)
    nearest = np.minimum(np.floor(k * (native_fps / fps) + 0.5).astype(np.int64), np.asarray(num_frames) - 1)
    return np.where(fps >= native_fps, k, nearest)
