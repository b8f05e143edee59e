"""Check a shard folder before reading it: every bad file named, with the reason and what it held.

:func:`scan` is what readers (the trainer's sources, ``xformer eval``, ``inspect``, ``stats``)
run at start-up; ``xformer verify`` is the full audit (recomputes samples).  Per shard, in
order of cost:

1. listed by the manifest and present; its size equals the manifest's ``bytes`` (a
   truncated or half-copied file is caught without reading it);
2. sha256 against the manifest, when ``sha256`` is ``"always"``, or ``"auto"`` and the
   dataset is at most ``SHA256_AUTO_BYTES`` (hashing runs at disk speed, so a large
   vertex dataset would take minutes at every start; ``xformer verify`` hashes always);
3. opens as HDF5; the attributes a reader needs; ``num_samples`` agrees with the manifest;
4. the datasets the reader needs exist with the schema's shapes (``synth.shards.schema``;
   ``vertices`` (N, V, 3), ``images`` (N,)), K and V and the crop size the same in every shard;
5. no NaN or inf in the small float inputs (read whole: readers load them whole anyway).

Per-sample arrays stored one sample per chunk (vertices, images) are checked when a
sample is read (the sources raise an error naming the shard and the sample).
"""
import json
import os
from dataclasses import dataclass, field
from typing import Callable, List, Optional, Sequence, Tuple, Union

import numpy as np

from ..atomic_io import sha256_file
from .schema import MANIFEST, expected_shape

__all__ = ["BadFile", "Scan", "scan", "checked_shards", "format_bad", "SHA256_AUTO_BYTES", "SHA256_MODES"]

SHA256_AUTO_BYTES = 1 << 30  # ~1-3 s of hashing on a local disk
SHA256_MODES = ("auto", "always", "never")
FINITE = ("keypoints_2d", "keypoints_2d_target", "keypoints_3d", "joints_3d", "camera")
_REQUIRED_ATTRS = ("num_samples", "crop_size", "keypoint_names")


@dataclass
class BadFile:
    path: str
    reason: str
    samples: Optional[int] = None  # samples it held (manifest or attributes), when known

    def __str__(self):
        held = f" [{self.samples} samples]" if self.samples is not None else ""
        return f"{self.path}: {self.reason}{held}"


@dataclass
class Scan:
    shards: List[Tuple[str, int]] = field(default_factory=list)  # usable (path, samples)
    bad: List[BadFile] = field(default_factory=list)
    hashed: bool = False

    @property
    def num_samples(self) -> int:
        """Samples in the usable shards."""
        return sum(n for _, n in self.shards)


def format_bad(bad: Sequence[BadFile]) -> str:
    """One message for all bad files: one line for one file, else a line per file after the summary."""
    if len(bad) == 1:
        return str(bad[0])
    n = sum(b.samples or 0 for b in bad)
    head = f"{len(bad)} bad file(s)" + (f" holding {n} samples" if n else "")
    return head + ":\n  " + "\n  ".join(str(b) for b in bad)


def _listing(path):
    """[(shard path, manifest record or None)], [BadFile] for the folder / file ``path``."""
    path = str(path)
    if not os.path.isdir(path):
        return [(path, None)], []
    man = os.path.join(path, MANIFEST)
    names = sorted(n for n in os.listdir(path) if n.startswith("shard-") and n.endswith(".h5"))
    if not os.path.exists(man):
        return [(os.path.join(path, n), None) for n in names], []
    try:
        with open(man) as f:
            recs = json.load(f)["shards"]
        out = [(os.path.join(path, str(r["file"])), r) for r in recs]
    except (OSError, ValueError, KeyError, TypeError) as e:
        bad = BadFile(man, f"unreadable manifest ({type(e).__name__}: {str(e)[:100]}); its shards are read "
                           f"without sizes and hashes")
        return [(os.path.join(path, n), None) for n in names], [bad]
    return out, []


def _h5_error(e):
    msg = str(e)
    if "(" in msg and msg.endswith(")"):  # h5py: "Unable to synchronously open file (truncated file: ...)"
        msg = msg[msg.index("(") + 1:-1]
    return msg[:160]


def scan(path: Union[str, os.PathLike], required: Sequence[str] = FINITE, optional: Sequence[str] = ("vertices",),
         sha256: str = "auto", finite: Sequence[str] = FINITE, sha256_auto_bytes: int = SHA256_AUTO_BYTES) -> Scan:
    """Check every shard of ``path`` (folder with or without manifest, or one file).

    ``required`` datasets must be present, ``optional`` ones are shape-checked when present.
    """
    import h5py
    if sha256 not in SHA256_MODES:
        raise ValueError(f"sha256 must be one of {SHA256_MODES}, got {sha256!r}")
    listing, bad = _listing(path)
    res = Scan(bad=bad)
    if not listing:
        return res
    total = sum(int(r.get("bytes", 0)) for _, r in listing if r)
    res.hashed = sha256 == "always" or (sha256 == "auto" and total <= sha256_auto_bytes)
    ref = {}  # keypoint names, crop size, vertex count of the first good shard
    for p, rec in listing:
        held = int(rec["num_samples"]) if rec and "num_samples" in rec else None
        reason, n = _check_one(h5py, p, rec, required, optional, finite, res.hashed, ref)
        if reason:
            res.bad.append(BadFile(p, reason, held if held is not None else n))
        else:
            res.shards.append((p, n))
    return res


def _check_one(h5py, p, rec, required, optional, finite, hashed, ref):
    """(reason or None, samples)."""
    if not os.path.exists(p):
        return "missing (listed in the manifest)", None
    size = os.path.getsize(p)
    if rec and "bytes" in rec and size != int(rec["bytes"]):
        return f"truncated or changed: {size} bytes, the manifest says {int(rec['bytes'])}", None
    if hashed and rec and rec.get("sha256"):
        digest = sha256_file(p)
        if digest != rec["sha256"]:
            return f"sha256 {digest[:12]}... does not match the manifest's {rec['sha256'][:12]}...", None
    try:
        f = h5py.File(p, "r")
    except OSError as e:
        return f"not a readable HDF5 file ({_h5_error(e)})", None
    try:
        with f:
            return _check_content(f, rec, required, optional, finite, ref)
    except (OSError, KeyError, ValueError, TypeError) as e:  # damaged inside: a dataset that cannot be read
        return f"unreadable content ({type(e).__name__}: {_h5_error(e)})", None


def _check_content(f, rec, required, optional, finite, ref):
    missing = [a for a in _REQUIRED_ATTRS if a not in f.attrs]
    if missing:
        return f"missing attribute(s) {missing} (not a keypoint shard)", None
    n = int(f.attrs["num_samples"])
    if rec and "num_samples" in rec and int(rec["num_samples"]) != n:
        return f"holds {n} samples, the manifest says {int(rec['num_samples'])}", n
    names = [x.decode() if isinstance(x, bytes) else str(x) for x in f.attrs["keypoint_names"]]
    k, crop = len(names), int(f.attrs["crop_size"])
    if "names" in ref and (names != ref["names"] or crop != ref["crop"]):
        return (f"keypoints ({k}: {','.join(names[:3])}...) or crop size {crop} differ from the other shards' "
                f"({len(ref['names'])}, crop {ref['crop']})"), n
    absent = [d for d in required if d not in f]
    if absent:
        hint = " (a keypoint shard, not an image shard)" if "images" in absent else ""
        return f"missing dataset(s) {absent}{hint}", n
    for name in list(required) + [d for d in optional if d in f]:
        ds = f[name]
        v = ref.get("V") or (ds.shape[1] if ds.ndim == 3 else -1)
        want = expected_shape(name, n, k, v, crop)
        if want is not None and tuple(ds.shape) != want:
            return f"{name} has shape {tuple(ds.shape)}, expected {want}", n
    for name in finite:
        if name in f and f[name].dtype.kind == "f":
            a = f[name][()]
            ok = np.isfinite(a.reshape(len(a), -1)).all(1)
            if not ok.all():
                bad = np.flatnonzero(~ok)
                return f"NaN or inf in {name} ({len(bad)} sample(s), first: sample {int(bad[0])})", n
    if "names" not in ref:
        ref.update(names=names, crop=crop)
    if "vertices" in f and "V" not in ref:
        ref["V"] = int(f["vertices"].shape[1]) if f["vertices"].ndim == 3 else None
    return None, n


def checked_shards(path: Union[str, os.PathLike], required: Sequence[str], skip_bad: bool = False,
                   sha256: str = "auto", log: Optional[Callable[[str], None]] = None) -> List[str]:
    """The usable shard files of ``path`` for a command: ``ValueError`` naming every bad file,
    unless ``skip_bad`` (then they are reported through ``log`` and left out)."""
    res = scan(path, required=required, optional=("vertices", "images", "keypoint_visibility"), sha256=sha256)
    if res.bad and not skip_bad:
        raise ValueError(format_bad(res.bad) + " (--skip-bad leaves bad files out)")
    if res.bad and log:
        log(f"--skip-bad: left out {format_bad(res.bad)}")
    if not res.shards:
        raise ValueError("no usable shards")
    return [p for p, _ in res.shards]
