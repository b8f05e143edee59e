"""Motion-set files: many clips of SMPL-24 motion in one compact ``.npz`` (no pickle).

The format (``FORMAT``, ``VERSION``; docs/synth.md), C clips and F frames in all:

    format           ()       str      "xformer-motion-set"
    version          ()       int      1
    metadata         ()       str      JSON: name, licence, acknowledgement, source, how it was built
    clip_names       (C,)     str      unique, e.g. "01/01_01"
    clip_offsets     (C+1,)   int64    clip c is frames [offsets[c], offsets[c + 1]); at least one frame
    clip_fps         (C,)     float64  frame rate of the stored frames (> 0)
    clip_split       (C,)     str      train | val | test: held-out sets are whole clips
    clip_source      (C,)     str      the file each clip was converted from
    clip_source_fps  (C,)     float64  that file's own frame rate
    source_frame     (F,)     int32    the source file's frame number of each stored frame
    pose             (F, 72)  float16 | float32   SMPL axis-angle, root first, y-up world
    trans            (F, 3)   float32  root translation, metres

Reading never unpickles (``allow_pickle=False``) and checks every key: a bad file raises
``MotionFileError`` naming the file, the key, what was expected and what was found.
"""
import json
import os
from dataclasses import dataclass, field
from typing import Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from smpl_layer import BodyModel

from ..atomic_io import atomic_open

FORMAT = "xformer-motion-set"
VERSION = 1
SPLITS = ("train", "val", "test")
DATA_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "data")  # synth/data
SHIPPED = {"cmu": os.path.join(DATA_DIR, "cmu_mb.npz")}  # source kind -> the motion set shipped for it
# float16 pose is used where its largest joint error on the open model stays below this: a
# 1.7 m body filling a 224-pixel crop has ~1 cm per pixel, so 2 mm is a fifth of a pixel
FLOAT16_MAX_MM = 2.0

KEYS = ("format", "version", "metadata", "clip_names", "clip_offsets", "clip_fps", "clip_split", "clip_source",
        "clip_source_fps", "source_frame", "pose", "trans")


class MotionFileError(ValueError):
    """A motion-set file that cannot be used; the message names the file and the key."""


@dataclass
class Clip:
    """One clip to write: frames already at ``fps``."""
    name: str
    fps: float
    pose: np.ndarray           # (n, 72) float32 axis-angle
    trans: np.ndarray          # (n, 3) float32
    split: str = "train"
    source: str = ""
    source_fps: float = 0.0
    source_frame: Optional[np.ndarray] = None   # (n,) the source file's frame numbers


@dataclass
class MotionSet:
    path: str
    names: List[str]
    offsets: np.ndarray        # (C+1,) int64
    fps: np.ndarray            # (C,) float64
    split: List[str]
    source: List[str]
    source_fps: np.ndarray     # (C,) float64
    source_frame: np.ndarray   # (F,) int32
    pose: np.ndarray           # (F, 72) float16 | float32, as stored
    trans: np.ndarray          # (F, 3) float32
    metadata: Dict = field(default_factory=dict)

    @property
    def num_frames(self) -> np.ndarray:
        """(C,) int64 frames per clip."""
        return np.diff(self.offsets)

    def clip(self, c: int, frames: Optional[np.ndarray] = None) -> Tuple[np.ndarray, np.ndarray]:
        """(pose (n, 72) float32, trans (n, 3) float32) of clip ``c``, all or some (``frames`` (n,)) of its frames."""
        a, b = int(self.offsets[c]), int(self.offsets[c + 1])
        rows = np.arange(a, b) if frames is None else a + np.asarray(frames, np.int64)
        return self.pose[rows].astype(np.float32), self.trans[rows].astype(np.float32)


# ---- writing -------------------------------------------------------------------

def write_motion_set(path: Union[str, os.PathLike], clips: Sequence[Clip], metadata: Mapping[str, object],
                     pose_dtype: str = "float16") -> Union[str, os.PathLike]:
    """Write clips (list of ``Clip``) atomically (``synth.atomic_io``); returns ``path``.

    The arrays are checked by the reader's own rules before anything is written.
    """
    if pose_dtype not in ("float16", "float32"):
        raise ValueError(f"pose_dtype must be float16 or float32, got {pose_dtype!r}")
    n = [len(c.pose) for c in clips]
    arrays = {
        "format": np.array(FORMAT), "version": np.array(VERSION, np.int64),
        "metadata": np.array(json.dumps(metadata, sort_keys=True)),
        "clip_names": np.array([c.name for c in clips], dtype=str),
        "clip_offsets": np.concatenate([[0], np.cumsum(n)]).astype(np.int64),
        "clip_fps": np.array([c.fps for c in clips], np.float64),
        "clip_split": np.array([c.split for c in clips], dtype=str),
        "clip_source": np.array([c.source for c in clips], dtype=str),
        "clip_source_fps": np.array([c.source_fps for c in clips], np.float64),
        "source_frame": np.concatenate([np.arange(k) if c.source_frame is None else np.asarray(c.source_frame)
                                        for c, k in zip(clips, n)]).astype(np.int32),
        "pose": np.concatenate([np.asarray(c.pose, np.float32).reshape(-1, 72) for c in clips]).astype(pose_dtype),
        "trans": np.concatenate([np.asarray(c.trans, np.float32).reshape(-1, 3) for c in clips]).astype(np.float32),
    }
    check_arrays(str(path), arrays)
    path = str(path)
    with atomic_open(path, "wb") as f:
        np.savez_compressed(f, **arrays)
    return path


# ---- reading and checking ------------------------------------------------------

def read_motion_set(path: Union[str, os.PathLike]) -> MotionSet:
    """Read and check a motion-set file; raises MotionFileError (file, key, expected, found)."""
    path = str(path)
    if not os.path.isfile(path):
        raise MotionFileError(f"{path}: no such motion file")
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in KEYS if k not in z.files]
            if missing:
                raise MotionFileError(f"{path}: key {missing[0]!r} missing (expected the keys {', '.join(KEYS)}; "
                                      f"found {', '.join(sorted(z.files)) or 'none'})")
            arrays = {}
            for k in KEYS:
                try:
                    arrays[k] = z[k]
                except ValueError as e:  # an object array: it would need unpickling
                    raise MotionFileError(f"{path}: key {k!r}: expected a plain array, found one that needs "
                                          f"pickle ({e})") from None
    except MotionFileError:
        raise
    except Exception as e:  # noqa: BLE001 - any failure to parse means not a motion file
        raise MotionFileError(f"{path}: not a readable .npz motion file ({type(e).__name__}: {str(e)[:120]})") \
            from None
    meta = check_arrays(path, arrays)
    return MotionSet(path, [str(s) for s in arrays["clip_names"]], arrays["clip_offsets"].astype(np.int64),
                     arrays["clip_fps"].astype(np.float64), [str(s) for s in arrays["clip_split"]],
                     [str(s) for s in arrays["clip_source"]], arrays["clip_source_fps"].astype(np.float64),
                     arrays["source_frame"].astype(np.int32), arrays["pose"],
                     arrays["trans"].astype(np.float32), meta)


def _fail(path, key, expected, found):
    raise MotionFileError(f"{path}: key {key!r}: expected {expected}, found {found}")


def _desc(a):
    return f"shape {a.shape} {a.dtype}"


def check_arrays(path: str, a: Mapping[str, np.ndarray]) -> Dict:
    """Check the arrays of a motion set (dict key -> array); returns the parsed metadata."""
    fmt = a["format"]
    if fmt.shape != () or fmt.dtype.kind != "U" or str(fmt) != FORMAT:
        _fail(path, "format", repr(FORMAT), repr(fmt.tolist()) if fmt.size < 4 else _desc(fmt))
    ver = a["version"]
    if ver.shape != () or ver.dtype.kind not in "iu" or not 1 <= int(ver) <= VERSION:
        _fail(path, "version", f"an integer in [1, {VERSION}]", ver.tolist() if ver.size < 4 else _desc(ver))
    try:
        meta = json.loads(str(a["metadata"])) if a["metadata"].shape == () else None
    except ValueError:
        meta = None
    if not isinstance(meta, dict):
        _fail(path, "metadata", "a 0-d string holding a JSON object", _desc(a["metadata"]))
    names = a["clip_names"]
    if names.ndim != 1 or names.dtype.kind != "U" or len(names) == 0:
        _fail(path, "clip_names", "(C,) strings, C >= 1", _desc(names))
    C = len(names)
    uniq, counts = np.unique(names, return_counts=True)
    if (counts > 1).any():
        _fail(path, "clip_names", "unique names", f"{str(uniq[counts > 1][0])!r} {int(counts.max())} times")
    if any(not str(s) for s in names):
        _fail(path, "clip_names", "non-empty names", "an empty name")
    off = a["clip_offsets"]
    if off.shape != (C + 1,) or off.dtype.kind not in "iu":
        _fail(path, "clip_offsets", f"({C + 1},) integers (C + 1 for C = {C} clips)", _desc(off))
    pose, trans = a["pose"], a["trans"]
    F = pose.shape[0] if pose.ndim == 2 else -1
    if pose.ndim != 2 or pose.shape[1] != 72 or pose.dtype not in (np.float16, np.float32):
        _fail(path, "pose", "(F, 72) float16 or float32 (SMPL-24 axis-angle)", _desc(pose))
    if trans.shape != (F, 3) or trans.dtype not in (np.float32, np.float64):
        _fail(path, "trans", f"({F}, 3) float32 like 'pose'", _desc(trans))
    if off[0] != 0 or off[-1] != F:
        _fail(path, "clip_offsets", f"first 0 and last {F} (the frames in 'pose')", f"{int(off[0])} .. {int(off[-1])}")
    n = np.diff(off)
    if (n <= 0).any():
        c = int(np.argmax(n <= 0))
        _fail(path, "clip_offsets", "at least one frame per clip", f"{int(n[c])} frames in clip {str(names[c])!r}")
    for key in ("clip_fps", "clip_source_fps"):
        v = a[key]
        if v.shape != (C,) or v.dtype.kind != "f":
            _fail(path, key, f"({C},) float (one per clip)", _desc(v))
        lo = 0.0 if key == "clip_fps" else -1.0  # a source rate may be unknown (0); a clip's own may not
        bad = ~(np.isfinite(v) & (v > lo))
        if bad.any():
            c = int(np.argmax(bad))
            _fail(path, key, "a positive, finite frame rate" if key == "clip_fps" else "a finite rate >= 0",
                  f"{float(v[c])} for clip {str(names[c])!r}")
    for key in ("clip_split", "clip_source"):
        v = a[key]
        if v.shape != (C,) or v.dtype.kind != "U":
            _fail(path, key, f"({C},) strings (one per clip)", _desc(v))
    bad = [str(s) for s in a["clip_split"] if str(s) not in SPLITS]
    if bad:
        _fail(path, "clip_split", f"one of {', '.join(SPLITS)}", repr(bad[0]))
    sf = a["source_frame"]
    if sf.shape != (F,) or sf.dtype.kind not in "iu":
        _fail(path, "source_frame", f"({F},) integers (one per frame)", _desc(sf))
    for key, v in (("pose", pose), ("trans", trans)):
        bad = ~np.isfinite(v).all(axis=1)
        if bad.any():
            row = int(np.argmax(bad))
            c = int(np.searchsorted(off, row, side="right") - 1)
            _fail(path, key, "finite values", f"NaN or inf in clip {str(names[c])!r} at frame {row - int(off[c])}")
    return meta


# ---- precision of the stored pose ------------------------------------------------

def float16_joint_error(pose: np.ndarray, model: BodyModel, chunk: int = 4096) -> Dict[str, float]:
    """Joint position error (mm) of float16-rounded pose against float32, on ``model`` with mean shape.

    pose (F, 72) float32. Returns {"max_mm", "mean_mm", "p99_mm"} over all joints of all
    frames; the root translation is float32 in the file and not part of the error.
    """
    pose = np.asarray(pose, np.float32)
    err = []
    betas = np.zeros((1, model.num_betas), np.float32)
    for a in range(0, len(pose), chunk):
        p32 = pose[a:a + chunk]
        p16 = p32.astype(np.float16).astype(np.float32)
        b = np.repeat(betas, len(p32), axis=0)
        j32 = model(p32, b, return_vertices=False).joints.astype(np.float64)
        j16 = model(p16, b, return_vertices=False).joints.astype(np.float64)
        err.append(np.linalg.norm(j16 - j32, axis=-1).ravel())
    e = np.concatenate(err) * 1000.0
    return {"max_mm": float(e.max()), "mean_mm": float(e.mean()), "p99_mm": float(np.percentile(e, 99))}
