"""Named keypoint sets: joint names, vertex regressors and their side check."""
import warnings
from dataclasses import dataclass
from typing import List, Optional, Sequence

import numpy as np

SMPL_JOINTS = [
    "pelvis", "L_hip", "R_hip", "spine1", "L_knee", "R_knee", "spine2", "L_ankle", "R_ankle", "spine3",
    "L_foot", "R_foot", "neck", "L_collar", "R_collar", "head", "L_shoulder", "R_shoulder", "L_elbow",
    "R_elbow", "L_wrist", "R_wrist", "L_hand", "R_hand",
]
_FINGERS = [f"{f}{i}" for f in ("index", "middle", "pinky", "ring", "thumb") for i in (1, 2, 3)]
SMPLH_JOINTS = SMPL_JOINTS[:22] + [f"L_{f}" for f in _FINGERS] + [f"R_{f}" for f in _FINGERS]
SMPLX_JOINTS = SMPL_JOINTS[:22] + ["jaw", "L_eye", "R_eye"] + SMPLH_JOINTS[22:]
JOINT_NAMES = {"smpl": SMPL_JOINTS, "smplh": SMPLH_JOINTS, "smplx": SMPLX_JOINTS}
SMPL_PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21]

COCO17 = [
    "nose", "L_eye", "R_eye", "L_ear", "R_ear", "L_shoulder", "R_shoulder", "L_elbow", "R_elbow",
    "L_wrist", "R_wrist", "L_hip", "R_hip", "L_knee", "R_knee", "L_ankle", "R_ankle",
]
COCO17_EDGES = [(15, 13), (13, 11), (16, 14), (14, 12), (11, 12), (5, 11), (6, 12), (5, 6), (5, 7), (6, 8),
                (7, 9), (8, 10), (1, 2), (0, 1), (0, 2), (1, 3), (2, 4), (3, 5), (4, 6)]
H36M17 = [
    "pelvis", "R_hip", "R_knee", "R_ankle", "L_hip", "L_knee", "L_ankle", "spine", "thorax", "neck",
    "head", "L_shoulder", "L_elbow", "L_wrist", "R_shoulder", "R_elbow", "R_wrist",
]
DEFAULT_NAMES = {"coco17": COCO17, "h36m17": H36M17}


def flip_permutation_from_names(names: Sequence[str]) -> List[int]:
    """Left/right swap from names like ``L_hip``/``R_hip``, ``left_knee``/``right_knee``."""
    pairs = (("L_", "R_"), ("left_", "right_"), ("Left", "Right"), ("l_", "r_"))
    index = {n: i for i, n in enumerate(names)}
    perm = list(range(len(names)))
    for i, n in enumerate(names):
        for a, b in pairs:
            for x, y in ((a, b), (b, a)):
                if n.startswith(x) and (y + n[len(x):]) in index:
                    perm[i] = index[y + n[len(x):]]
    return perm


# joint j of a left/right mirrored body (or keypoint j of a flipped image) is joint FLIP[j] of the original
SMPL24_FLIP = flip_permutation_from_names(SMPL_JOINTS)
COCO17_FLIP = flip_permutation_from_names(COCO17)

# SMPL's 24 joints inside the larger trees: SMPL's hands are the first index-finger joints.
SMPL24_IN = {"smpl": list(range(24)), "smplh": list(range(22)) + [22, 37], "smplx": list(range(22)) + [25, 40]}


@dataclass
class KeypointSet:
    """A named set of K keypoints; ``regressor`` is (K, V), or None for the model's joints."""

    name: str
    names: List[str]
    regressor: Optional[np.ndarray] = None
    joint_ids: Optional[List[int]] = None  # when regressor is None: which model joints

    @property
    def num_keypoints(self):
        return len(self.names)


def load_regressor(source, num_vertices, where="regressor"):
    """A (K, V) array or a ``.npy`` path -> float32 (K, V), checked."""
    label = str(source) if isinstance(source, (str, bytes)) or hasattr(source, "__fspath__") else where
    if not isinstance(source, np.ndarray):
        try:
            source = np.load(source, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise ValueError(f"{label}: cannot read keypoint regressor ({e})") from e
    reg = np.asarray(source, dtype=np.float32)
    if reg.ndim != 2 or reg.shape[1] != num_vertices:
        raise ValueError(f"{label}: keypoint regressor should be (K, {num_vertices}), found {reg.shape}")
    if not np.isfinite(reg).all():
        raise ValueError(f"{label}: keypoint regressor contains NaN or inf")
    return reg


def check_sides(names, points, label):
    """Warn when left/right keypoints sit on the wrong side (SMPL's left is +x).

    points: (K, 3) keypoints on the rest mesh. Returns the swapped pairs.
    """
    idx = {n: i for i, n in enumerate(names)}
    swapped = []
    for n, i in idx.items():
        if n.startswith("L_") and "R_" + n[2:] in idx:
            j = idx["R_" + n[2:]]
            if points[i, 0] < points[j, 0]:
                swapped.append(n[2:])
    if swapped:
        warnings.warn(f"{label}: left and right rows look swapped for {swapped} "
                      f"(left keypoints lie at -x on the rest mesh; public copies of this regressor differ)",
                      stacklevel=3)
    return swapped
