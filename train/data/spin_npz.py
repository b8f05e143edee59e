"""The field's preprocessed dataset files (SPIN, PARE, CLIFF, ... layout) as a data source.

One ``.npz`` per split (Human3.6M, 3DPW, MPI-INF-3DHP, COCO-EFT, MPII, ...):

===========  ==============  ===========================================================
key          shape           meaning
===========  ==============  ===========================================================
imgname      (N,) str        image path relative to the dataset's image root
center       (N, 2)          crop centre, image pixels
scale        (N,)            crop side / 200 px
part         (N, 24, 3)      2D keypoints in pixels + visibility, SPIN's 24-joint order
                             (absent in some 3DPW releases: then images are needed)
                             or (N, 17, 3) in Human3.6M's or MPI-INF-3DHP's 17-joint order
S            (N, 24, 4)      optional: 3D joints (metres, camera frame) + confidence
                             (or (N, 17, 4), the order of ``part``)
pose, shape  (N, 72), (N,10) optional: SMPL parameters
has_smpl     (N,)            optional: 1 where pose/shape are valid (default: 1 if present)
gender       (N,) str        optional: 'm' / 'f' (/ 'n')
===========  ==============  ===========================================================

SPIN's order (:data:`SPIN24_NAMES`): 0 R ankle, 1 R knee, 2 R hip, 3 L hip, 4 L knee,
5 L ankle, 6 R wrist, 7 R elbow, 8 R shoulder, 9 L shoulder, 10 L elbow, 11 L wrist,
12 neck, 13 head top, 14 pelvis, 15 thorax, 16 spine, 17 jaw, 18 head, 19 nose, 20 L
eye, 21 R eye, 22 L ear, 23 R ear.  A joint with confidence 0 is unlabelled.

The 17-joint files (MMPose's Human3.6M body3d files, MPI-INF-3DHP test files) keep
these keys with their datasets' own orders, :data:`H36M17_NAMES` and
:data:`MPI3DHP17_NAMES`; they are read into SPIN's slots by name
(:data:`H36M17_TO_SPIN24`, :data:`MPI3DHP17_TO_SPIN24`), the slots a file lacks
unlabelled.  Which 17-joint order a file holds is told by its geometry (the head
above the ankles and the pelvis under the shoulders in one order only), or given.

:func:`read_spin_npz` reads and checks a file (no pickle: string arrays only);
:class:`SpinNpzSource` turns rows into training / evaluation samples: the 2D of
``part`` mapped by name onto the network's keypoint set (COCO-17 from SPIN's
nose, eyes, ears and limbs), in the normalised coordinates of the file's crop
(``center``, ``scale``), the image crop when an image root is given, and the 3D
of ``S`` on the network's joints that share a name with SPIN's (an
approximation: SPIN's joints follow the LSP/H36M definitions, the body model's
its own; unmatched and unlabelled joints are NaN, which the losses and metrics
mask).  Missing keys switch the matching
terms off for those samples.
"""
from __future__ import annotations

import re
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np

from smpl_layer import H36M17

from .augment import augment_sample
from .crop import SquareCrop, crop_from_center_scale
from .sample import make_sample

__all__ = ["SPIN24_NAMES", "SPIN24_TO_COCO17", "LSP14_FROM_SPIN24", "J17_FROM_SPIN24", "SpinArrays",
           "H36M17_NAMES", "MPI3DHP17_NAMES", "H36M17_TO_SPIN24", "MPI3DHP17_TO_SPIN24", "JOINT_ORDERS",
           "joint_order_17",
           "SpinFileError", "read_spin_npz", "SpinNpzSource", "name_mapping", "parse_imgname", "ImageInfo",
           "group_rows"]

SPIN24_NAMES = ["R_ankle", "R_knee", "R_hip", "L_hip", "L_knee", "L_ankle", "R_wrist", "R_elbow",
                "R_shoulder", "L_shoulder", "L_elbow", "L_wrist", "neck", "head_top", "pelvis", "thorax",
                "spine", "jaw", "head", "nose", "L_eye", "R_eye", "L_ear", "R_ear"]
#: COCO-17 keypoint i is SPIN joint SPIN24_TO_COCO17[i]
SPIN24_TO_COCO17 = [19, 20, 21, 22, 23, 9, 8, 10, 7, 11, 6, 3, 2, 4, 1, 5, 0]
#: the 14 evaluation joints of the ground truth, as SPIN's evaluation takes them: the 12
#: limb joints, the neck and the H36M head (18; not the LSP head top 13)
LSP14_FROM_SPIN24 = list(range(13)) + [18]
#: MPI-INF-3DHP's 17: the 14 + pelvis, spine, jaw (SPIN's J24_TO_J17)
J17_FROM_SPIN24 = LSP14_FROM_SPIN24 + [14, 16, 17]
PELVIS, R_HIP, L_HIP = 14, 2, 3

#: Human3.6M's 17 joints (MMPose's body3d files, the usual regressor order; 9 is the neck base / nose)
H36M17_NAMES = list(H36M17)
#: MPI-INF-3DHP's 17 test joints (``univ_annot3`` of the test set)
MPI3DHP17_NAMES = ["head_top", "neck", "R_shoulder", "R_elbow", "R_wrist", "L_shoulder", "L_elbow", "L_wrist",
                   "R_hip", "R_knee", "R_ankle", "L_hip", "L_knee", "L_ankle", "pelvis", "spine", "head"]
#: SPIN slot(s) of each Human3.6M joint, as SPIN's H36M_TO_J17 pairs them: the thorax is
#: the LSP neck (and SPIN's thorax), the neck base SPIN's jaw, the head SPIN's H36M head
H36M17_TO_SPIN24 = [(14,), (2,), (1,), (0,), (3,), (4,), (5,), (16,), (12, 15), (17,), (18,), (9,), (10,), (11,),
                    (8,), (7,), (6,)]
#: SPIN slot of each MPI-INF-3DHP joint (SPIN's own 3DHP files: head top 13, head 18)
MPI3DHP17_TO_SPIN24 = [(13,), (12,), (8,), (7,), (6,), (9,), (10,), (11,), (2,), (1,), (0,), (3,), (4,), (5,),
                       (14,), (16,), (18,)]
JOINT_ORDERS = {"h36m17": (H36M17_NAMES, H36M17_TO_SPIN24), "3dhp17": (MPI3DHP17_NAMES, MPI3DHP17_TO_SPIN24)}
#: per 17-joint order: (head, (ankles), pelvis, (shoulders)), for telling the orders apart
_UPRIGHT = {"h36m17": (10, (3, 6), 0, (11, 14)), "3dhp17": (16, (10, 13), 14, (2, 5))}


class SpinFileError(ValueError):
    """A file that does not follow the layout; the message names the file and the key."""


@dataclass
class SpinArrays:
    path: str
    imgname: np.ndarray               # (N,) str
    center: np.ndarray                # (N, 2) float64
    scale: np.ndarray                 # (N,) float64
    part: np.ndarray                  # (N, 24, 3) float64
    S: Optional[np.ndarray] = None    # (N, 24, 4) float64
    pose: Optional[np.ndarray] = None  # (N, 72)
    shape: Optional[np.ndarray] = None  # (N, 10)
    has_smpl: Optional[np.ndarray] = None  # (N,) bool
    gender: Optional[np.ndarray] = None    # (N,) 'm' | 'f' | 'n'
    has_part: bool = True                  # False: the file holds no 2D (part is all unlabelled)
    joint_order: str = "spin24"            # the file's order: spin24 | h36m17 | 3dhp17 (read into SPIN's slots)

    def __len__(self):
        return len(self.imgname)

    @property
    def crops(self) -> SquareCrop:
        return crop_from_center_scale(self.center, self.scale)


def _get(z, key, path):
    try:
        return z[key]
    except ValueError:  # an object array: would need pickle
        raise SpinFileError(f"{path}: key {key!r} is stored as Python objects (loading it would need pickle); "
                            f"re-save it as a plain array, e.g. np.savez(..., {key}=np.asarray(x, str))") from None
    except (OSError, zipfile.BadZipFile) as e:
        raise SpinFileError(f"{path}: key {key!r} cannot be read ({e})") from None


def _shape_check(arr, key, path, shape, numeric=True):
    n = shape[0]
    ok = arr.ndim == len(shape) and all(s is None or a == s for a, s in zip(arr.shape, shape))
    if not ok:
        want = "(" + ", ".join("N" if s is None or (i == 0 and s == n) else str(s) for i, s in enumerate(shape)) + ")"
        raise SpinFileError(f"{path}: key {key!r} should be {want} with N = {n}, found {arr.shape}")
    if numeric:
        if not np.issubdtype(arr.dtype, np.number) and arr.dtype != bool:
            raise SpinFileError(f"{path}: key {key!r} should be numeric, found dtype {arr.dtype}")
        if not np.isfinite(arr).all():
            bad = int(np.argmax((~np.isfinite(arr.reshape(len(arr), -1))).any(1)))
            raise SpinFileError(f"{path}: key {key!r} holds NaN or inf (first at row {bad})")
    return arr


def _upright_share(a: np.ndarray, order: str) -> float:
    """Share of rows of (N, 17, 3+) joints (y down) whose head is above the ankles and pelvis below the
    shoulders when read in ``order``; rows without those joints labelled do not count."""
    head, ankles, pelvis, shoulders = _UPRIGHT[order]
    idx = [head, *ankles, pelvis, *shoulders]
    lab = (a[:, idx, -1] > 0).all(1) if a.shape[-1] > 2 else np.ones(len(a), bool)
    if not lab.any():
        return float("nan")
    y = a[lab, :, 1]
    ok = (y[:, head] < y[:, list(ankles)].mean(1)) & (y[:, pelvis] > y[:, list(shoulders)].mean(1))
    return float(ok.mean())


def joint_order_17(part: Optional[np.ndarray], S: Optional[np.ndarray], path="") -> str:
    """'h36m17' or '3dhp17': the order of a 17-joint file, from its 3D (else its 2D; y down in both)."""
    for key, a in (("S", S), ("part", part)):
        if a is None:
            continue
        share = {o: _upright_share(a, o) for o in _UPRIGHT}
        if all(np.isfinite(v) for v in share.values()):
            h, d = share["h36m17"], share["3dhp17"]
            if h > 0.5 > d:
                return "h36m17"
            if d > 0.5 > h:
                return "3dhp17"
            raise SpinFileError(f"{path}: key {key!r} has 17 joints in neither Human3.6M's nor MPI-INF-3DHP's "
                                f"order as far as the bodies show (upright in {h:.0%} / {d:.0%} of rows); "
                                "give the order (--joint-order h36m17 | 3dhp17)")
    raise SpinFileError(f"{path}: 17 joints without the labelled head, ankles, pelvis and shoulders that tell "
                        "Human3.6M's order from MPI-INF-3DHP's; give the order (--joint-order h36m17 | 3dhp17)")


def _to_spin24(a: np.ndarray, order: str) -> np.ndarray:
    """(N, 17, C) in a 17-joint order -> (N, 24, C) in SPIN's slots (the others all zero: unlabelled)."""
    out = np.zeros((a.shape[0], 24, a.shape[2]), a.dtype)
    for j, slots in enumerate(JOINT_ORDERS[order][1]):
        for s in slots:
            out[:, s] = a[:, j]
    return out


def _joint_array(z, key, p, n, width):
    """``key`` as (N, J, width) with J 24 or 17 (S may lack its confidence column: all labelled)."""
    a = _get(z, key, p)
    if key == "S" and a.ndim == 3 and a.shape[2] == 3 and a.shape[1] in (17, 24):
        a = np.concatenate([a, np.ones(a.shape[:2] + (1,), a.dtype)], -1)
    if a.ndim != 3 or a.shape[0] != n or a.shape[1] not in (17, 24) or a.shape[2] != width:
        raise SpinFileError(f"{p}: key {key!r} should be (N, 24, {width}) (SPIN's joints) or (N, 17, {width}) "
                            f"(Human3.6M's / MPI-INF-3DHP's) with N = {n}, found {a.shape}")
    return _shape_check(a, key, p, a.shape).astype(np.float64)


def read_spin_npz(path, joint_order: str = "auto") -> SpinArrays:
    """Read and check a file of the layout above (raises :class:`SpinFileError`).

    ``joint_order``: 'auto' (24 joints: SPIN's; 17: told by the geometry), 'spin24', 'h36m17', '3dhp17'."""
    if joint_order not in ("auto", "spin24", *JOINT_ORDERS):
        raise SpinFileError(f"joint order {joint_order!r}: expected auto, spin24, {', '.join(JOINT_ORDERS)}")
    p = Path(path)
    try:
        z = np.load(p, allow_pickle=False)
    except (OSError, ValueError, zipfile.BadZipFile) as e:
        raise SpinFileError(f"{p}: not a readable .npz file ({e})") from None
    if not hasattr(z, "files"):
        raise SpinFileError(f"{p}: a single array, not an .npz archive of named arrays")
    with z:
        keys = set(z.files)
        missing = [k for k in ("imgname", "center", "scale") if k not in keys]
        if missing:
            raise SpinFileError(f"{p}: missing key(s) {missing}; the file has {sorted(keys)}")
        imgname = _get(z, "imgname", p)
        if imgname.ndim != 1 or imgname.dtype.kind not in "US":
            raise SpinFileError(f"{p}: key 'imgname' should be (N,) strings, found {imgname.dtype} {imgname.shape}")
        n = len(imgname)
        imgname = imgname.astype(str)
        center = _shape_check(_get(z, "center", p), "center", p, (n, 2)).astype(np.float64)
        scale = _shape_check(_get(z, "scale", p), "scale", p, (n,)).astype(np.float64)
        if (scale <= 0).any():
            raise SpinFileError(f"{p}: key 'scale' must be > 0 (row {int(np.argmax(scale <= 0))})")
        part = _joint_array(z, "part", p, n, 3) if "part" in keys else None
        S = _joint_array(z, "S", p, n, 4) if "S" in keys else None
        counts = {k: a.shape[1] for k, a in (("part", part), ("S", S)) if a is not None}
        if len(set(counts.values())) > 1:
            raise SpinFileError(f"{p}: 'part' has {counts['part']} joints and 'S' {counts['S']}; expected the same")
        order = "spin24" if set(counts.values()) <= {24} else joint_order
        if order == "spin24" and set(counts.values()) == {17}:
            raise SpinFileError(f"{p}: joint order spin24 given, but the file holds 17 joints")
        if order == "auto":
            order = joint_order_17(part, S, p)
        if order != "spin24":
            part = None if part is None else _to_spin24(part, order)
            S = None if S is None else _to_spin24(S, order)
        if S is not None:
            _check_metres(S, p)
        # some releases (3DPW) hold no 2D: every keypoint unlabelled
        out = SpinArrays(str(p), imgname, center, scale, np.zeros((n, 24, 3)) if part is None else part,
                         has_part=part is not None, joint_order=order)
        out.S = S
        if "pose" in keys or "shape" in keys:
            for k in ("pose", "shape"):
                if k not in keys:
                    raise SpinFileError(f"{p}: has {'pose' if k == 'shape' else 'shape'} but no {k!r}")
            out.pose = _shape_check(_get(z, "pose", p), "pose", p, (n, 72)).astype(np.float64)
            out.shape = _shape_check(_get(z, "shape", p), "shape", p, (n, 10)).astype(np.float64)
            hs = _get(z, "has_smpl", p) if "has_smpl" in keys else np.ones(n)
            out.has_smpl = _shape_check(np.asarray(hs), "has_smpl", p, (n,)) > 0
        if "gender" in keys:
            out.gender = _genders(_get(z, "gender", p), n, p)
    return out


def _check_metres(S: np.ndarray, path):
    """Pelvis-relative joints of a body span about a metre: millimetres would be ~1000 x that."""
    lab = S[..., 3] > 0
    rel = np.linalg.norm(S[..., :3] - S[:, PELVIS:PELVIS + 1, :3], axis=-1)[lab & lab[:, PELVIS:PELVIS + 1]]
    if rel.size and np.median(rel) > 10:
        raise SpinFileError(f"{path}: key 'S' should be metres; its joints lie a median {np.median(rel):.0f} "
                            "units from the pelvis (millimetres? divide by 1000)")


def _genders(g, n, path) -> np.ndarray:
    if g.shape != (n,) or g.dtype.kind not in "US":
        raise SpinFileError(f"{path}: key 'gender' should be (N,) strings 'm'/'f', found {g.dtype} {g.shape}")
    first = np.char.lower(np.char.strip(g.astype(str)))
    out = np.array([s[:1] if s else "n" for s in first.tolist()])
    bad = sorted(set(out.tolist()) - {"m", "f", "n"})
    if bad:
        raise SpinFileError(f"{path}: key 'gender' holds {bad}; expected 'm', 'f' (or 'n' for neutral)")
    return out


def name_mapping(target_names: Sequence[str], source_names: Sequence[str] = SPIN24_NAMES) -> np.ndarray:
    """(len(target),) index into the source for each target name, -1 where the source lacks it."""
    index = {n: i for i, n in enumerate(source_names)}
    return np.array([index.get(n, -1) for n in target_names], np.int64)


@dataclass
class ImageInfo:
    sequence: str         # H36M: subject_action_subaction; else the image's sequence folder
    group: str            # what results are tabulated by: the H36M action, else the sequence
    camera: str = ""      # H36M camera id ('' elsewhere)


_H36M = re.compile(r"(S\d+)_(.+?)\.(\d{8})_(\d+)")
_GENERIC_DIRS = {"images", "imagesequence", "imagefiles", "frames", "img", "imgs", "rgb", "jpg", "."}


def parse_imgname(name: str) -> ImageInfo:
    """Sequence, table group and camera from an image name.

    Human3.6M (``S9_Directions_1.54138969_000001.jpg``): sequence ``S9_Directions_1``,
    group the action ``Directions`` (subaction number dropped), camera ``54138969``.
    Elsewhere (``imageFiles/downtown_walking_00/image_00001.jpg``,
    ``TS1/imageSequence/img_000001.jpg``): the nearest folder that is not a generic
    image folder, for both sequence and group.
    """
    p = Path(str(name))
    m = _H36M.fullmatch(p.stem) if p.stem else None
    if m:
        subject, action, camera = m.group(1), m.group(2), m.group(3)
        return ImageInfo(f"{subject}_{action}", re.sub(r"[ _]\d+$", "", action), camera)
    for part in reversed(p.parts[:-1]):
        if part.lower() not in _GENERIC_DIRS:
            return ImageInfo(part, part)
    return ImageInfo("", "")


class SpinNpzSource:
    """Rows of a :func:`read_spin_npz` file as trainer samples (``__len__`` + ``get(index, rng)``).

    ``keypoint_names``: the network's input keypoints (default COCO-17);
    ``joint_names``: its output joints (3D targets by name; None: no 3D targets);
    ``root_index``: its root joint, whose 3D is the SPIN pelvis (else the mid-hip);
    ``image_root``: folder the ``imgname`` paths are relative to ('' = no images);
    ``joint_order``: of a 17-joint file (:func:`read_spin_npz`).
    """

    def __init__(self, path, name: str = "spin", augment=None, flip_maps=None,
                 keypoint_names: Optional[Sequence[str]] = None, joint_names: Optional[Sequence[str]] = None,
                 root_index: int = 0, image_root: str = "", image_size: int = 224, max_samples: int = 0,
                 joint_order: str = "auto"):
        from train.model import COCO17_NAMES

        self.arrays = path if isinstance(path, SpinArrays) else read_spin_npz(path, joint_order)
        self.name, self.augment, self.flip_maps = name, augment, flip_maps
        self.image_root, self.image_size = (Path(image_root) if image_root else None), int(image_size)
        names = list(keypoint_names) if keypoint_names is not None else list(COCO17_NAMES)
        self.kp_map = name_mapping(names)
        if (self.kp_map >= 0).sum() < 6:
            raise SpinFileError(f"{self.arrays.path}: only {(self.kp_map >= 0).sum()} of the network's keypoints "
                                f"{names[:4]}... exist in SPIN's 24 joints")
        if not self.arrays.has_part and not image_root:
            raise SpinFileError(f"{self.arrays.path}: no 'part' (2D keypoints): the keypoint branch has no input; "
                                "give the images (--image-root; with --decoded-keypoints it reads the heatmaps)")
        self.j_map = None if joint_names is None or self.arrays.S is None else name_mapping(joint_names)
        self.root_index = int(root_index)
        self.n = len(self.arrays) if not max_samples else min(int(max_samples), len(self.arrays))
        self.crops = self.arrays.crops
        self.info = [parse_imgname(s) for s in self.arrays.imgname[: self.n]]
        if self.image_root is not None and self.n:
            first = self.image_root / self.arrays.imgname[0]
            if not first.is_file():
                raise SpinFileError(f"{self.arrays.path}: image {first} not found (imgname[0] under the image root)")

    def __len__(self):
        return self.n

    def keypoint_input(self, index) -> np.ndarray:
        """(len(index), K, 3) float32 normalised x, y + visibility of rows ``index``."""
        idx = np.atleast_1d(np.asarray(index))
        part = self.arrays.part[idx]
        ok = self.kp_map >= 0
        kp = part[:, np.where(ok, self.kp_map, 0)]
        vis = (kp[..., 2] > 0) & ok[None]
        xy = self.crops[idx].to_normalized(kp[..., :2]) * vis[..., None]
        return np.concatenate([xy, vis[..., None]], -1).astype(np.float32)

    def joints_target(self, i: int) -> Optional[np.ndarray]:
        """(J, 3) float32 root-relative 3D on the network's joints, NaN rows where unlabelled (None: no 3D).

        NaN marks a joint without a label (it travels with the joint through flips; the
        losses and metrics mask non-finite targets).
        """
        if self.j_map is None:
            return None
        s = self.arrays.S[i]
        conf = s[:, 3] > 0
        if conf[PELVIS]:
            root = s[PELVIS, :3]
        elif conf[R_HIP] and conf[L_HIP]:
            root = 0.5 * (s[R_HIP, :3] + s[L_HIP, :3])
        else:
            return None
        src = np.where(self.j_map >= 0, self.j_map, 0)
        lab = (self.j_map >= 0) & conf[src]
        j = np.where(lab[:, None], s[src, :3] - root, np.nan)
        j[self.root_index] = 0.0
        return j.astype(np.float32)

    def get(self, index: int, rng: Optional[np.random.Generator] = None) -> Dict:
        from .images import crop_square, read_image, to_network

        i = int(index)
        inp = self.keypoint_input(i)[0]
        vis = inp[:, 2].copy()
        target = inp[:, :2] if self.arrays.has_part else None
        s = make_sample(inp.copy(), target, vis if target is not None else None, joints_3d=self.joints_target(i),
                        sequence=f"{self.name}:{self.info[i].sequence}")
        if self.image_root is not None:
            c = self.crops[i]
            img = read_image(self.image_root / self.arrays.imgname[i])
            s["image"] = crop_square(img, float(c.cx), float(c.cy), float(c.side), self.image_size)
        if rng is not None and self.augment is not None:
            augment_sample(s, self.augment, rng, self.flip_maps, self.image_size)
        if self.image_root is not None:
            s["image"] = to_network(s["image"])
            s["has_image"] = np.float32(1)
        return s


def group_rows(values: List[str]) -> Dict[str, np.ndarray]:
    """{value: rows} in first-seen order."""
    out: Dict[str, List[int]] = {}
    for i, v in enumerate(values):
        out.setdefault(v, []).append(i)
    return {k: np.asarray(v, np.int64) for k, v in out.items()}
