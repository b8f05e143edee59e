"""BvhSource: every ``*.bvh`` under a folder, retargeted to SMPL-24 (``load_bvh_smpl``).

Files are scanned once (read, mapped and retargeted: a file that fails gets a reason
naming its line and is skipped, listed in the manifest) and the results are cached
by size and mtime, like the AMASS scan. A sequence's native frames are the file's
frames less the cgspeed T-pose frame where there is one; ``frame_numbers`` gives the
file's own numbers for the shards' ``frame_index``. No shapes are stored with BVH, so
the generator samples one per sequence for the open model, as for AMASS.
"""
import hashlib
import json
import os
from pathlib import Path
from typing import Callable, List, Optional, Union

import numpy as np

from ..scan_cache import find_files, scan_files, sequences_of
from ..source import Motion, MotionSource, SequenceInfo, Skipped
from .load import load_bvh_smpl
from .reader import BvhError
from .skeletons import SkeletonMap, skeleton_spec


def find_bvh_files(root: Union[str, os.PathLike]) -> List[str]:
    """Relative paths ('/'-separated) of the ``*.bvh`` files under ``root``, sorted."""
    return find_files(root, lambda name: name.lower().endswith(".bvh"))


def skeleton_key(spec: Union[str, SkeletonMap]) -> str:
    """What identifies a skeleton choice in the scan cache: its name, or the YAML map's content."""
    m = skeleton_spec(spec)
    if isinstance(m, SkeletonMap) and m.origin != "built-in":
        return "yaml:" + hashlib.sha256(json.dumps(m.describe(), sort_keys=True).encode()).hexdigest()
    return m if isinstance(m, str) else m.name


def _scan_one(args):
    root, rel, skeleton = args
    path = os.path.join(root, rel)
    try:
        m = load_bvh_smpl(path, skeleton)
    except BvhError as e:  # the reason goes with the file's name: drop the path the message starts with
        msg = str(e)
        return rel, None, msg[len(path) + 2:] if msg.startswith(path + ": ") else msg
    return rel, {"num_frames": int(len(m.pose)), "fps": m.fps, "first_frame": int(m.frame_index[0]),
                 "skeleton": m.skeleton}, None


class BvhSource(MotionSource):
    """The BVH files under ``root`` with one skeleton choice (``auto``, a built-in name or a YAML map)."""

    kind = "bvh"

    def __init__(self, root: Union[str, os.PathLike], skeleton: Union[str, SkeletonMap] = "auto",
                 cache_path: Optional[str] = None, workers: int = 1,
                 log: Optional[Callable[[str], None]] = None) -> None:
        self.root = str(Path(root).resolve())
        if not os.path.isdir(self.root):
            raise FileNotFoundError(f"{root}: BVH root is not a folder")
        self.skeleton = skeleton
        self._key = skeleton_key(skeleton)  # a bad map fails here, before any file is read
        self._seqs, self._skipped = self._scan(cache_path, workers, log)
        self._last = (None, None)

    def _scan(self, cache_path, workers, log):
        files = find_bvh_files(self.root)
        known = scan_files(self.root, files, _scan_one, lambda f: (self.root, f, self.skeleton), cache_path,
                           key=self._key, workers=workers, min_parallel=4, log=log, label="BVH")
        return sequences_of(known, lambda f, i: SequenceInfo(
            f, i["num_frames"], i["fps"], "neutral", {"first_frame": i["first_frame"], "skeleton": i["skeleton"]}))

    def sequences(self) -> List[SequenceInfo]:
        return self._seqs

    def skipped(self) -> List[Skipped]:
        return self._skipped

    def _motion(self, index):
        """The retargeted file (the last one is kept: a shard asks for each sequence once)."""
        if self._last[0] != index:
            info = self._seqs[index]
            path = os.path.join(self.root, info.name)
            try:
                m = load_bvh_smpl(path, self.skeleton)
            except BvhError as e:  # it was fine when scanned: the plan cannot skip it any more
                raise BvhError(f"{e} (the file changed since it was scanned; rerun to rescan)") from None
            if len(m.pose) != info.num_frames or int(m.frame_index[0]) != info.meta["first_frame"]:
                raise BvhError(f"{path}: changed since it was scanned ({len(m.pose)} frames, expected "
                               f"{info.num_frames}); rerun to rescan")
            self._last = (index, m)
        return self._last[1]

    def load(self, index: int, frames: np.ndarray) -> Motion:
        m = self._motion(index)
        frames = np.asarray(frames)
        return Motion(m.pose[frames], m.trans[frames], None, "neutral")

    def frame_numbers(self, index: int, frames: np.ndarray) -> np.ndarray:
        return np.asarray(frames, np.int64) + self._seqs[index].meta["first_frame"]

    def __getstate__(self):  # workers get the scan, not the last file's frames
        state = dict(self.__dict__)
        state["_last"] = (None, None)
        return state

    def fingerprint(self) -> dict:
        return {"kind": self.kind, "root": self.root, "skeleton": self._key,
                "sequences": hashlib.sha256(json.dumps(
                    [(s.name, s.num_frames, s.fps, s.meta["first_frame"]) for s in self._seqs]).encode()).hexdigest()}
