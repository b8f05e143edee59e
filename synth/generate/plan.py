"""The sample plan: which (sequence, frame) each global sample index takes, and the shard layout.

All subsampled frames of all sequences, in the source's order, form a list of T
entries; global sample g of N takes entry floor(g T / N). N = T (the default) is one
pass over the data; N < T spreads the samples evenly over it; N > T repeats frames
(each repeat gets its own augmentation, keyed by g). Samples stay in sequence order
so that a shard reads few sequence files; shards hold consecutive global indices,
and job i of n takes shards i, i + n, i + 2n, ... Nothing here depends on workers.
"""
import hashlib
import json
from dataclasses import dataclass
from typing import List, Optional, Sequence, Tuple

import numpy as np

from ..motion.source import SequenceInfo, subsample_count, subsample_frames


@dataclass
class Plan:
    names: List[str]
    genders: List[str]
    native_frames: np.ndarray   # (S,) int64
    native_fps: np.ndarray      # (S,) float64
    counts: np.ndarray          # (S,) int64 samples per sequence after subsampling
    fps: float
    num_samples: int
    samples_per_shard: int

    @classmethod
    def build(cls, sequences: Sequence[SequenceInfo], fps: float, num_samples: Optional[int] = None,
              samples_per_shard: int = 4096) -> "Plan":
        """The plan of ``num_samples`` samples (None: T, one pass) over ``sequences`` subsampled to ``fps``."""
        nf = np.array([s.num_frames for s in sequences], np.int64)
        nfps = np.array([s.fps for s in sequences], np.float64)
        counts = np.array([subsample_count(n, f, fps) for n, f in zip(nf, nfps)], np.int64)
        total = int(counts.sum())
        if total == 0:
            raise ValueError("the motion source has no usable frames (no sequences, or all were skipped)")
        return cls([s.name for s in sequences], [s.gender for s in sequences], nf, nfps, counts, float(fps),
                   int(num_samples or total), int(samples_per_shard))

    @property
    def total_frames(self) -> int:
        """T: the subsampled frames of all sequences."""
        return int(self.counts.sum())

    @property
    def num_shards(self) -> int:
        return -(-self.num_samples // self.samples_per_shard)

    def shard_range(self, shard: int) -> Tuple[int, int]:
        """[start, stop) global sample indices of shard ``shard``."""
        start = shard * self.samples_per_shard
        return start, min(start + self.samples_per_shard, self.num_samples)

    def shards_for_job(self, job_index: int, job_count: int) -> List[int]:
        """Shards job ``job_index`` of ``job_count`` writes: job_index, job_index + job_count, ..."""
        return list(range(job_index, self.num_shards, job_count))

    def locate(self, g: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Global indices (n,) -> (sequence indices (n,), native frame indices (n,))."""
        g = np.asarray(g, np.int64)
        flat = (g * self.total_frames) // self.num_samples
        ends = np.cumsum(self.counts)
        seq = np.searchsorted(ends, flat, side="right")
        k = flat - (ends[seq] - self.counts[seq])
        return seq, subsample_frames(k, self.native_fps[seq], self.fps, self.native_frames[seq])

    def samples_per_sequence(self) -> np.ndarray:
        """(S,) how many of the N samples each sequence receives."""
        seq, _ = self.locate(np.arange(self.num_samples))
        return np.bincount(seq, minlength=len(self.names))

    @property
    def hash(self) -> str:
        """sha256 hex digest of everything that decides which frame each sample takes."""
        h = hashlib.sha256()
        h.update(json.dumps([self.names, self.genders, self.native_frames.tolist(), self.native_fps.tolist(),
                             self.fps, self.num_samples, self.samples_per_shard]).encode())
        return h.hexdigest()
