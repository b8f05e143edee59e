"""AMASS motion files: SMPL+H ``*_poses.npz`` and SMPL-X ``*_stageii.npz``.

Robust to the variants of the releases:
``gender`` as str, bytes or a 0-d array; ``mocap_framerate`` or ``mocap_frame_rate``,
non-integer; ``dmpls`` missing; 16 or 10 betas. Shape files (``shape.npz``,
``*_stagei.npz``) are not sequences and are skipped silently.

SMPL-H / SMPL-X -> SMPL pose: body joints 0-21 unchanged; SMPL's two hand joints
(22, 23) take the first index-finger joint of each hand (SMPL-H 22 and 37, SMPL-X
25 and 40), never ``poses[:, :72]`` (which puts finger rotations on the hands).
"""
import hashlib
import json
import os
import re
from pathlib import Path
from typing import Any, Callable, Dict, Iterable, List, Optional, Tuple, Union

import numpy as np

from smpl_layer.rotations import axis_angle_to_matrix, matrix_to_axis_angle

from ..geometry import Z_UP_TO_Y_UP
from . import npz_rows, scan_cache
from .scan_cache import scan_files, sequences_of
from .source import Motion, MotionSource, SequenceInfo, Skipped

# pose-vector width -> (layout, start of the left index1 joint, start of the right index1 joint)
LAYOUTS = {
    156: ("smplh", 66, 111),    # root, 21 body, 15 left-hand, 15 right-hand joints
    165: ("smplx", 75, 120),    # root, 21 body, jaw, 2 eyes, 15 + 15 hand joints
    72: ("smpl", 66, 69),       # already SMPL (some converted datasets)
    66: ("body", None, None),   # body only: SMPL hands left at rest
}

# Official AMASS split (by subset). Folder names changed between releases: match on aliases.
_ALIASES = {
    "humaneva": "HumanEva", "mpihdm05": "MPI_HDM05", "hdm05": "MPI_HDM05", "sfu": "SFU",
    "mpimosh": "MPI_mosh", "mosh": "MPI_mosh", "transitionsmocap": "Transitions_mocap",
    "transitions": "Transitions_mocap", "ssmsynced": "SSM_synced", "ssm": "SSM_synced",
    "biomotionlabntroje": "BMLrub", "bmlrub": "BMLrub", "mpilimits": "MPI_Limits", "poseprior": "MPI_Limits",
    "dfaust67": "DFaust_67", "dfaust": "DFaust_67", "eyesjapandataset": "Eyes_Japan_Dataset",
    "tcdhandmocap": "TCD_handMocap", "tcdhands": "TCD_handMocap",
}
SPLIT_SUBSETS = {"val": ("HumanEva", "MPI_HDM05", "SFU", "MPI_mosh"), "test": ("Transitions_mocap", "SSM_synced")}


def canonical_subset(name: str) -> str:
    """One name per AMASS subset across releases ("HDM05" and "MPI_HDM05" are one subset)."""
    key = re.sub(r"[^a-z0-9]", "", name.lower())
    return _ALIASES.get(key, name)


def subset_key(name: str) -> str:
    """Case- and punctuation-insensitive identity of a subset ("cmu" is "CMU", "HDM05" is "MPI_HDM05")."""
    return re.sub(r"[^a-z0-9]", "", canonical_subset(name).lower())


def split_of(subset: str) -> str:
    """The official AMASS split of a subset: train | val | test."""
    c = canonical_subset(subset)
    for split, names in SPLIT_SUBSETS.items():
        if c in names:
            return split
    return "train"


def is_sequence_file(name: str) -> bool:
    """Whether a file name is a motion sequence (not a shape file or anything else)."""
    if name == "shape.npz" or name.endswith("_stagei.npz"):
        return False
    return name.endswith("_poses.npz") or name.endswith("_stageii.npz")


def find_files(root: Union[str, os.PathLike]) -> List[str]:
    """Relative paths of the sequence files under ``root``, sorted (the plan's order)."""
    return scan_cache.find_files(root, is_sequence_file)


class BadSequence(ValueError):
    """A sequence file that cannot be used; the message is the one-line reason."""


def _scalar(z, key):
    v = np.asarray(z[key])
    if v.dtype == object:
        v = np.asarray(v.item() if v.shape == () else v.ravel()[0])
    if v.size != 1:
        raise BadSequence(f"{key!r} should be a scalar, found shape {v.shape}")
    return v.reshape(()).item()


def parse_gender(value: Any) -> str:
    """str, bytes, 0-d or 1-element array of either -> neutral | male | female."""
    v = np.asarray(value)
    if v.size == 1:
        v = v.reshape(()).item()
    if isinstance(v, bytes):
        v = v.decode("utf-8", "replace")
    g = str(v).strip().strip("\x00").lower()
    if g in ("m", "male", "man"):
        return "male"
    if g in ("f", "female", "woman"):
        return "female"
    return "neutral"


def _gender(z):
    try:
        return parse_gender(z["gender"])
    except ValueError:  # an object array (pickled): never unpickle data files
        return "neutral"


def read_sequence(path: Union[str, os.PathLike], frames: Optional[np.ndarray] = None) -> Dict[str, Any]:
    """Read and check one AMASS file; raises BadSequence with a reason.

    Returns {"poses": (N, 156|165|72|66), "trans": (N, 3), "fps": float, "gender": str,
    "betas": (S,) float64 or None, "num_frames": N}. With ``frames`` ((n,) native frame
    numbers) "poses" and "trans" hold those n frames only, read without the rest of the
    file where it allows (``npz_rows``), and only they are checked for NaN and inf; "num_frames" is still
    the file's N. Reading a whole file is for a first look at it (a scan): it checks every
    member's CRC.
    """
    try:
        with np.load(path, allow_pickle=False) as z:
            keys = set(z.files)

            def rows(key):  # (frames asked for or all, the member's shape)
                if frames is None:
                    a = z[key]
                    return a, a.shape
                return npz_rows.member_rows(z, key, frames)

            if "poses" in keys:
                poses, shape = rows("poses")
            elif {"root_orient", "pose_body"} <= keys:  # split-key variant of the newer releases
                names = ["root_orient", "pose_body"] + (["pose_hand"] if "pose_hand" in keys else [])
                parts = [rows(k) for k in names]
                counts = [s[0] if len(s) else None for _, s in parts]
                if len(set(counts)) != 1 or any(len(s) != 2 for _, s in parts):
                    raise BadSequence(f"{', '.join(repr(k) for k in names)} should be (N, 3k) arrays of one N, "
                                      f"found shapes {', '.join(str(s) for _, s in parts)}")
                # root, body[, left + right hand]: SMPL+H order
                poses = np.concatenate([a for a, _ in parts], axis=1)
                shape = (counts[0], sum(s[1] for _, s in parts))
            else:
                raise BadSequence(f"no 'poses' array (keys: {sorted(keys)})")
            trans, trans_shape = rows("trans") if "trans" in keys else (None, None)
            rate_key = "mocap_framerate" if "mocap_framerate" in keys else (
                "mocap_frame_rate" if "mocap_frame_rate" in keys else None)
            if rate_key is None:
                raise BadSequence("no frame rate ('mocap_framerate' or 'mocap_frame_rate')")
            fps = float(_scalar(z, rate_key))
            gender = _gender(z) if "gender" in keys else "neutral"
            betas = np.asarray(z["betas"], np.float64).ravel() if "betas" in keys else None
    except BadSequence:
        raise
    except Exception as e:  # noqa: BLE001 - any failure to parse a file makes it unusable, not the run
        raise BadSequence(f"unreadable ({type(e).__name__}: {str(e)[:120]})") from None
    poses = np.asarray(poses)
    if len(shape) != 2 or shape[1] not in LAYOUTS:
        raise BadSequence(f"'poses' should be (N, 156|165|72|66), found {tuple(shape)}")
    n = shape[0]
    if n == 0:
        raise BadSequence("no frames")
    if trans is None:
        trans, trans_shape = np.zeros((len(poses), 3)), (n, 3)
    trans = np.asarray(trans)
    if tuple(trans_shape) != (n, 3):
        raise BadSequence(f"'trans' should be ({n}, 3) like 'poses', found {tuple(trans_shape)}")
    if not (np.isfinite(fps) and fps > 0):
        raise BadSequence(f"frame rate should be a positive number, found {fps}")
    if not np.issubdtype(poses.dtype, np.floating) or not np.issubdtype(trans.dtype, np.floating):
        raise BadSequence(f"'poses'/'trans' should be floating point, found {poses.dtype}/{trans.dtype}")
    if not (np.isfinite(poses).all() and np.isfinite(trans).all()):
        raise BadSequence("'poses' or 'trans' contains NaN or inf")
    if betas is not None and not np.isfinite(betas).all():
        raise BadSequence("'betas' contains NaN or inf")
    return {"poses": poses, "trans": trans, "fps": fps, "gender": gender, "betas": betas, "num_frames": int(n)}


def to_smpl_pose(poses: np.ndarray) -> np.ndarray:
    """(N, 156|165|72|66) -> (N, 72): body 0-21 plus SMPL hands from each hand's index1 joint."""
    layout, left, right = LAYOUTS[poses.shape[1]]
    out = np.zeros((poses.shape[0], 72), np.float64)
    out[:, :66] = poses[:, :66]
    if left is not None:
        out[:, 66:69] = poses[:, left:left + 3]
        out[:, 69:72] = poses[:, right:right + 3]
    return out


def z_up_to_y_up(root_orient: np.ndarray, trans: np.ndarray,
                 rest_pelvis: Optional[np.ndarray] = None) -> Tuple[np.ndarray, np.ndarray]:
    """Rotate a z-up sequence to y-up about the origin, root orientation and translation together.

    root_orient (N, 3) axis-angle, trans (N, 3). Returns the y-up (root_orient (N, 3), trans (N, 3)) float64.

    The body's pelvis sits at J0 + trans, so trans' = R (trans + J0) - J0 (a rotation
    about the origin, not the pelvis); ``rest_pelvis`` is J0 (3,) of the body the sequence was fitted with,
    zero when unknown (then only trans is off, by (R - I) J0; root orientation is exact).
    """
    j0 = np.zeros(3) if rest_pelvis is None else np.asarray(rest_pelvis, np.float64)
    R = Z_UP_TO_Y_UP
    root = matrix_to_axis_angle(R @ axis_angle_to_matrix(np.asarray(root_orient, np.float64)))
    trans = (np.asarray(trans, np.float64) + j0) @ R.T - j0
    return root, trans


def _scan_one(args):
    root, rel = args
    path = os.path.join(root, rel)
    try:
        d = read_sequence(path)
    except BadSequence as e:
        return rel, None, str(e)
    return rel, {"num_frames": int(d["poses"].shape[0]), "fps": d["fps"], "gender": d["gender"],
                 "width": int(d["poses"].shape[1]),
                 "num_betas": 0 if d["betas"] is None else int(d["betas"].size)}, None


class AmassSource(MotionSource):
    """AMASS sequences under ``root``, filtered by split and subsets."""

    kind = "amass"

    def __init__(self, root: Union[str, os.PathLike], split: Optional[str] = None, subsets: Iterable[str] = (),
                 exclude_subsets: Iterable[str] = (), cache_path: Optional[str] = None, workers: int = 1,
                 rest_pelvis: Optional[Callable[[np.ndarray], np.ndarray]] = None,
                 log: Optional[Callable[[str], None]] = None) -> None:
        self.root = str(Path(root).resolve())
        if not os.path.isdir(self.root):
            raise FileNotFoundError(f"{root}: AMASS root is not a folder")
        self.split = split
        self.include = {subset_key(s) for s in subsets}
        self.exclude = {subset_key(s) for s in exclude_subsets}
        self.rest_pelvis = rest_pelvis  # callable(betas (S,)) -> J0 (3,), for an exact y-up translation
        self._seqs, self._skipped = self._scan(cache_path, workers, log)

    def _selected(self, rel):
        subset = rel.split("/")[0]
        key = subset_key(subset)
        if (self.include and key not in self.include) or key in self.exclude:
            return False
        return self.split is None or split_of(subset) == self.split

    def _scan(self, cache_path, workers, log):
        files = [f for f in find_files(self.root) if self._selected(f)]
        cache = scan_files(self.root, files, _scan_one, lambda f: (self.root, f), cache_path, workers=workers,
                           log=log, label="AMASS")
        return sequences_of(cache, lambda f, i: SequenceInfo(
            f, i["num_frames"], i["fps"], i["gender"],
            {"subset": canonical_subset(f.split("/")[0]), "width": i["width"]}))

    def sequences(self) -> List[SequenceInfo]:
        return self._seqs

    def skipped(self) -> List[Skipped]:
        return self._skipped

    def load(self, index: int, frames: np.ndarray) -> Motion:
        """Native frames ``frames`` (n,) of sequence ``index`` as a y-up SMPL Motion (pose (n, 72), trans (n, 3))."""
        info = self._seqs[index]
        path = os.path.join(self.root, info.name)
        frames = np.asarray(frames, np.int64)
        if len(frames) and (frames.min() < 0 or frames.max() >= info.num_frames):
            raise IndexError(f"{path}: frames {frames.min()}..{frames.max()} asked of {info.num_frames}")
        try:
            d = read_sequence(path, frames)  # the scan read it whole; now only the frames used
        except BadSequence as e:  # it was fine when scanned: the plan cannot skip it any more
            raise BadSequence(f"{path}: {e} (the file changed since it was scanned; rerun to rescan)") from None
        if d["num_frames"] != info.num_frames:
            raise BadSequence(f"{path}: changed since it was scanned ({d['num_frames']} frames, "
                              f"expected {info.num_frames}); rerun to rescan")
        pose = to_smpl_pose(d["poses"])
        j0 = None
        if self.rest_pelvis is not None and d["betas"] is not None:
            j0 = self.rest_pelvis(d["betas"])
        pose[:, :3], trans = z_up_to_y_up(pose[:, :3], d["trans"], j0)
        betas = None if d["betas"] is None else d["betas"].astype(np.float32)
        return Motion(pose.astype(np.float32), trans.astype(np.float32), betas, info.gender)

    def fingerprint(self) -> dict:
        return {"kind": self.kind, "root": self.root, "split": self.split,
                "sequences": hashlib.sha256(json.dumps(
                    [(s.name, s.num_frames, s.fps) for s in self._seqs]).encode()).hexdigest()}
