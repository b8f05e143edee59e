"""MotionFileSource: the clips of a motion-set file (``synth.motion.motion_file``), plus optional pose variety.

Sequences, in this order: the file's clips of the selected split (file order), then with
pose variety (``synth.config.PoseVarietyConfig``) each selected clip's mirror image
("NAME~mirror"), its perturbed copies ("NAME~perturbed-K", K = 1..), and the random-pose
sequences ("random-pose/NNNNN", train split, ``RANDOM_PER_SEQUENCE`` frames each, one
frame per sample at the run's rate). Copies keep their clip's split, so a held-out clip
stays held out with everything made from it. Perturbations are keyed by the clip's index
in the file and the copy number, so a clip gets the same copies whatever the split.
"""
import hashlib
import json
import os
from dataclasses import asdict
from typing import Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from ..atomic_io import sha256_file
from ..config import PoseVarietyConfig
from . import pose_variety as pv
from .motion_file import MotionFileError, read_motion_set
from .source import Motion, MotionSource, SequenceInfo

RANDOM_PER_SEQUENCE = 100
MAX_COPIES = 1 << 10  # perturbation key: clip index * MAX_COPIES + copy


class MotionFileSource(MotionSource):
    kind = "motion-file"

    def __init__(self, path: Union[str, os.PathLike], split: Optional[str] = None,
                 variety: Optional[PoseVarietyConfig] = None, seed: int = 0, fps: float = 10.0,
                 kind: str = "motion-file") -> None:
        self.kind = kind
        self.path = os.path.abspath(str(path))
        self.split = None if split in (None, "all") else split
        self.variety = variety or PoseVarietyConfig()
        self.seed = int(seed if self.variety.seed is None else self.variety.seed)
        self.data = read_motion_set(self.path)
        self.sha256 = sha256_file(self.path)
        d = self.data
        chosen = [c for c in range(len(d.names)) if self.split is None or d.split[c] == self.split]
        if not chosen:
            have = sorted(set(d.split))
            raise MotionFileError(f"{self.path}: key 'clip_split': expected clips of split {self.split!r}, "
                                  f"found only {', '.join(have)}")
        n = d.num_frames
        # (kind, clip index in the file, copy) per sequence, beside its SequenceInfo
        self._entries, self._seqs = [], []

        def add(entry, name, frames, fps_, c):
            self._entries.append(entry)
            meta = {"split": d.split[c] if c is not None else "train", "kind": entry[0]}
            if c is not None:
                meta["source"] = d.source[c]
            self._seqs.append(SequenceInfo(name, int(frames), float(fps_), "neutral", meta))

        for c in chosen:
            add(("clip", c, 0), d.names[c], n[c], d.fps[c], c)
        v = self.variety
        if v.mirror:
            for c in chosen:
                add(("mirror", c, 0), f"{d.names[c]}~mirror", n[c], d.fps[c], c)
        for k in range(1, v.perturbed_copies + 1):
            for c in chosen:
                add(("perturbed", c, k), f"{d.names[c]}~perturbed-{k}", n[c], d.fps[c], c)
        if v.random_poses and self.split in (None, "train"):
            for s in range(-(-v.random_poses // RANDOM_PER_SEQUENCE)):
                frames = min(RANDOM_PER_SEQUENCE, v.random_poses - s * RANDOM_PER_SEQUENCE)
                add(("random", None, s), f"random-pose/{s:05d}", frames, fps, None)

    @property
    def metadata(self) -> Dict:
        return self.data.metadata

    def sequences(self) -> List[SequenceInfo]:
        return self._seqs

    def load(self, index: int, frames: np.ndarray) -> Motion:
        return self.load_many([(index, frames)])[0]

    def load_many(self, requests: Sequence[Tuple[int, np.ndarray]]) -> List[Motion]:
        out = []
        for i, frames in requests:
            what, c, k = self._entries[i]
            frames = np.asarray(frames, np.int64)
            if what == "random":
                pose = pv.random_poses(self.seed, k, frames)
                trans = np.zeros((len(frames), 3), np.float32)
            else:
                pose, trans = self.data.clip(c, frames)
                if what == "mirror":
                    pose, trans = pv.mirror_pose(pose), pv.mirror_trans(trans)
                elif what == "perturbed":
                    params = pv.perturbation(self.seed, c * MAX_COPIES + k, self.variety.perturbation_deg)
                    pose = pv.perturb(pose, frames / self.data.fps[c], params)
            out.append(Motion(pose, trans, None, "neutral"))
        return out

    def fingerprint(self) -> dict:
        return {"kind": self.kind, "file": os.path.basename(self.path), "sha256": self.sha256, "split": self.split,
                "pose_variety": asdict(self.variety), "variety_seed": self.seed,
                "sequences": hashlib.sha256(json.dumps(
                    [(s.name, s.num_frames, s.fps) for s in self._seqs]).encode()).hexdigest()}
