"""Detector-like 2D errors on the input keypoints, as pure functions over a chunk of samples.

The recipe (docs/synth.md, "Detector-like 2D errors") follows how peers train lifters
for real detections: each keypoint is displaced on the COCO OKS scale of the person in
graded classes (good / jitter / miss, Pose2Mesh's ``synthesize_pose``), left/right pairs
are swapped, a per-sequence bias is shared by all frames of a motion (WHAM), crops cut
the body at a border, self-occluded keypoints fail more often, whole groups (face; neck
and head) are absent as some sources give them, and a confidence falls with the error
(MotionBERT). Only the input keypoints change: targets and camera stay exact.

Pixel coordinates are crop pixels (x right, y down); 3D points are root-relative camera
frame metres (orthographic along z, z forward: a smaller z is nearer the camera).
"""
from dataclasses import dataclass
from typing import Dict, List, Mapping, Sequence, Tuple

import numpy as np

from smpl_layer import SMPL_JOINTS, SMPL_PARENTS

from . import rng as R

# Keypoint types: the rates and OKS sigmas are per type; a name's type is its name without
# the side prefix, or the type of the body part it sits on.
TYPES = ("nose", "eye", "ear", "shoulder", "elbow", "wrist", "hip", "knee", "ankle",
         "torso", "neck", "head", "foot", "hand")
_TYPE_OF_NAME = {  # names of the H36M-17 and SMPL-24 sets that are not COCO types
    "pelvis": "torso", "spine": "torso", "spine1": "torso", "spine2": "torso", "spine3": "torso",
    "thorax": "neck", "collar": "shoulder",
}
# COCO's per-keypoint OKS sigmas; the types COCO lacks take CrowdPose's head-top / neck sigma
# (.079), the hips' for torso points (as vaguely placed), the ankles' for feet, the wrists' for hands.
TYPE_SIGMA = {"nose": .026, "eye": .025, "ear": .035, "shoulder": .079, "elbow": .072, "wrist": .062,
              "hip": .107, "knee": .087, "ankle": .089, "torso": .107, "neck": .079, "head": .079,
              "foot": .089, "hand": .062}
# Keypoint groups a source may not give at all (docs/synth.md): face points (Human3.6M and
# H36M-trained detectors), neck and head (COCO-style detectors; COCO-17 has neither).
FACE_TYPES = ("nose", "eye", "ear")
HEAD_NAMES = ("neck", "head", "head_top")  # by name: H36M's thorax is of the neck type but stays

# Body capsules for the self-occlusion test: radius in metres by the bone's child joint.
_BONE_RADIUS = {"spine1": .12, "spine2": .12, "spine3": .12, "neck": .07, "head": .09, "L_collar": .08,
                "R_collar": .08, "L_hip": .09, "R_hip": .09, "L_knee": .07, "R_knee": .07, "L_ankle": .05,
                "R_ankle": .05, "L_foot": .04, "R_foot": .04, "L_shoulder": .05, "R_shoulder": .05,
                "L_elbow": .05, "R_elbow": .05, "L_wrist": .04, "R_wrist": .04, "L_hand": .04, "R_hand": .04}

# The person's box: detectors and COCO frame the whole body; the keypoints' box is smaller
# (no head top, no soles, no finger tips). The ratio of the open body's projected mesh box
# area to its keypoints' box area, median over the shipped CMU motions' samples (docs/synth.md);
# h36m17 (no regressor in the open body's file) takes smpl24's: both span head to ankles.
BODY_BOX_OVER_KEYPOINT_BOX = {"coco17": 1.49, "h36m17": 1.29, "smpl24": 1.29}

# Variates of a sample key (synth.rng): field f uses slots SLOT_DETECTOR + 256 f + (0 .. 255).
_F_CLASS, _F_RADIUS, _F_ANGLE, _F_SWAP, _F_DROPOUT, _F_OCCLUDED, _F_CONF = 0, 1, 2, 3, 4, 5, 6  # _F_CONF: 6, 7 (pairs)
_F_SAMPLE = 8       # per sample: truncation (flag, side, cut), face group, head group, confidence factor, clean
_F_BIAS = 0         # on sequence keys: fields 0 (radius) and 1 (angle)
_FIELD = 256
MAX_KEYPOINTS = _FIELD // 2  # the confidence noise's Gaussian pairs fill two fields


def _slot(field: int) -> int:
    return R.SLOT_DETECTOR + _FIELD * field


def keypoint_type(name: str) -> str:
    """The type of keypoint ``name`` (one of TYPES); ValueError for a name of no known type."""
    base = name[2:] if name[:2] in ("L_", "R_") else name
    t = _TYPE_OF_NAME.get(base, base)
    if t not in TYPES:
        raise ValueError(f"keypoint {name!r} has no detector-noise type (known: {', '.join(TYPES)})")
    return t


def keypoint_types(names: Sequence[str]) -> List[str]:
    """(K,) type of each keypoint name."""
    return [keypoint_type(n) for n in names]


def oks_sigmas(names: Sequence[str]) -> np.ndarray:
    """(K,) float64 OKS sigmas of the keypoints ``names``."""
    return np.array([TYPE_SIGMA[t] for t in keypoint_types(names)])


def per_type(names: Sequence[str], values: Mapping[str, float]) -> np.ndarray:
    """(K,) float64: ``values[type]`` of each keypoint."""
    return np.array([float(values[t]) for t in keypoint_types(names)])


def flip_pairs(names: Sequence[str]) -> np.ndarray:
    """(P, 2) int64 indices of the (L_x, R_x) pairs among ``names``."""
    idx = {n: i for i, n in enumerate(names)}
    pairs = [(i, idx["R_" + n[2:]]) for n, i in idx.items() if n.startswith("L_") and "R_" + n[2:] in idx]
    return np.array(pairs, np.int64).reshape(-1, 2)


def person_area(target: np.ndarray, box_ratio: float, area_factor: float) -> np.ndarray:
    """(N,) s^2, the person's OKS area in pixels^2, from the exact keypoints target (N, K, 2).

    s^2 = area_factor * box_ratio * (w h of the keypoints' box): box_ratio turns the
    keypoints' box into the body's, area_factor the body's box into its segment area."""
    xy = np.asarray(target, np.float64)
    wh = xy.max(axis=1) - xy.min(axis=1)
    return area_factor * box_ratio * np.maximum(wh[:, 0] * wh[:, 1], 1.0)


def ks_radius(ks: float, s2: np.ndarray, sigmas: np.ndarray) -> np.ndarray:
    """(N, K) pixel distance at which a keypoint's OKS falls to ``ks``: sqrt(-2 ln(ks) s^2 (2 sigma)^2).

    s2 (N,) areas, sigmas (K,)."""
    return np.sqrt(-2.0 * np.log(ks) * np.asarray(s2, np.float64)[:, None] * (2.0 * sigmas[None]) ** 2)


def oks(distance: np.ndarray, s2: np.ndarray, sigmas: np.ndarray) -> np.ndarray:
    """(N, K) OKS exp(-d^2 / (2 s^2 (2 sigma)^2)) of pixel distances (N, K); s2 (N,), sigmas (K,)."""
    return np.exp(-np.asarray(distance, np.float64) ** 2 / (2.0 * s2[:, None] * (2.0 * sigmas[None]) ** 2))


def _disc(u_radius: np.ndarray, u_angle: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(..., 2) offsets, radius uniform in [lo, hi) and direction uniform (Pose2Mesh's draw)."""
    r = lo + (hi - lo) * u_radius
    a = 2.0 * np.pi * u_angle
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)


def sequence_bias(sequence_keys: np.ndarray, num_keypoints: int) -> np.ndarray:
    """(N, K, 2) unit-disc offsets (uniform in the disc) shared by the samples of one sequence.

    sequence_keys (N,) from ``synth.rng.sequence_key``; scaled by the caller to pixels."""
    k = np.asarray(sequence_keys, np.int64)
    u_r = R.uniform(k, _slot(_F_BIAS), num_keypoints)
    u_a = R.uniform(k, _slot(_F_BIAS + 1), num_keypoints)
    return _disc(np.sqrt(u_r), u_a, 0.0, 1.0)  # sqrt: uniform over the disc's area


def self_occlusion(keypoints_3d: np.ndarray, joints_3d: np.ndarray) -> np.ndarray:
    """(N, K) bool: keypoints behind a body capsule.

    keypoints_3d (N, K, 3), joints_3d (N, 24, 3) SMPL joints, camera frame metres. A
    keypoint is occluded when a bone's capsule (segment between a joint and its parent,
    radius by bone) covers it in the image (orthographic: x, y) and the capsule's axis at
    the closest point lies more than its radius nearer the camera; the radius keeps a
    keypoint's own limb, whose surface it sits under, from hiding it.
    """
    kp = np.asarray(keypoints_3d, np.float64)
    j = np.asarray(joints_3d, np.float64)
    child = np.arange(1, 24)
    parent = np.array(SMPL_PARENTS)[child]
    radius = np.array([_BONE_RADIUS.get(SMPL_JOINTS[c], .05) for c in child])
    a, b = j[:, None, parent], j[:, None, child]               # (N, 1, S, 3)
    abx, aby, abz = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1], b[..., 2] - a[..., 2]
    apx, apy = kp[:, :, None, 0] - a[..., 0], kp[:, :, None, 1] - a[..., 1]   # (N, K, S)
    t = np.clip((apx * abx + apy * aby) / np.maximum(abx * abx + aby * aby, 1e-12), 0.0, 1.0)
    dx, dy = apx - t * abx, apy - t * aby
    z = a[..., 2] + t * abz
    covered = (dx * dx + dy * dy < radius ** 2) & (z < kp[:, :, None, 2] - radius)
    return covered.any(axis=2)


def truncation_window(keys: np.ndarray, target: np.ndarray, size: int, prob: float, cut: Sequence[float],
                      side_weights: Sequence[float]) -> np.ndarray:
    """(N, 4) float64 visible window (x0, y0, x1, y1) of each crop, in crop pixels.

    Untruncated crops see all of [0, size)^2. A share ``prob`` of them is cut at one border
    (left, right, top, bottom, drawn by ``side_weights``): a line crosses the keypoints' box
    (N, K, 2) a fraction ``cut`` (lo, hi) of its extent in from that side, and nothing of the
    image lies beyond it (as for a person at the image border, whose crop is padded)."""
    keys = np.asarray(keys, np.int64)
    xy = np.asarray(target, np.float64)
    N = len(keys)
    u = R.uniform(keys, _slot(_F_SAMPLE), 3)
    win = np.tile(np.array([0.0, 0.0, float(size), float(size)]), (N, 1))
    if prob <= 0:
        return win
    w = np.asarray(side_weights, np.float64)
    side = np.searchsorted(np.cumsum(w) / w.sum(), u[:, 1], side="right")
    side = np.minimum(side, 3)
    f = cut[0] + (cut[1] - cut[0]) * u[:, 2]
    lo, hi = xy.min(axis=1), xy.max(axis=1)                     # (N, 2)
    ext = hi - lo
    line = np.where((side % 2 == 0)[:, None], lo + f[:, None] * ext, hi - f[:, None] * ext)  # per axis
    axis = np.where(side < 2, 0, 1)
    rows = np.arange(N)
    starts = side % 2 == 0  # left or top: the window starts at the line; right or bottom: it ends there
    col = np.where(starts, axis, 2 + axis)
    value = line[rows, axis]
    moved = np.where(starts, np.maximum(win[rows, col], value), np.minimum(win[rows, col], value))
    cut_rows = u[:, 0] < prob
    win[rows[cut_rows], col[cut_rows]] = moved[cut_rows]
    return win


def crop_window(keys: np.ndarray, target: np.ndarray, size: int, cfg) -> np.ndarray:
    """(N, 4) visible window of each crop under the recipe ``cfg`` (``truncation_window``; the
    samples left clean see the whole crop). keys (N,), target (N, K, 2) exact crop pixels."""
    win = truncation_window(keys, target, size, cfg.truncation_prob, cfg.truncation_cut, cfg.truncation_sides)
    win[clean_samples(keys, cfg.clean_prob)] = (0.0, 0.0, float(size), float(size))
    return win


def inside_window(xy: np.ndarray, window: np.ndarray) -> np.ndarray:
    """(N, K) bool: points xy (N, K, 2) inside windows (N, 4) [x0, x1) x [y0, y1)."""
    w = window[:, None]
    return (xy[..., 0] >= w[..., 0]) & (xy[..., 0] < w[..., 2]) & (xy[..., 1] >= w[..., 1]) & (xy[..., 1] < w[..., 3])


def _float32_within(lo: np.ndarray, hi: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Bounds (float32 values, as float64) inside [lo, hi): stored as float32, a clipped point stays inside."""
    lo32, hi32 = lo.astype(np.float32), hi.astype(np.float32)
    lo32 = np.where(lo32 < lo, np.nextafter(lo32, np.float32(np.inf)), lo32)
    hi32 = np.nextafter(np.where(hi32 > hi, np.nextafter(hi32, np.float32(-np.inf)), hi32), np.float32(-np.inf))
    return lo32.astype(np.float64), hi32.astype(np.float64)


def sample_classes(keys: np.ndarray, jitter_rate: np.ndarray, miss_rate: np.ndarray, occluded: np.ndarray,
                   occlusion_factor: float) -> np.ndarray:
    """(N, K) int8 error class: 0 good, 1 jitter, 2 miss.

    jitter_rate, miss_rate (K,) per keypoint; occluded (N, K) bool keypoints take both
    rates times ``occlusion_factor`` (their sum capped at 1, miss first)."""
    keys = np.asarray(keys, np.int64)
    K = len(jitter_rate)
    u = R.uniform(keys, _slot(_F_CLASS), K)
    f = np.where(occluded, occlusion_factor, 1.0)
    p_miss = np.minimum(miss_rate[None] * f, 1.0)
    p_jit = np.minimum(jitter_rate[None] * f, 1.0 - p_miss)
    return np.where(u < p_miss, 2, np.where(u < p_miss + p_jit, 1, 0)).astype(np.int8)


def sample_swaps(keys: np.ndarray, pairs: np.ndarray, rate: np.ndarray) -> np.ndarray:
    """(N, P) bool: left/right pairs (P, 2) whose detections trade places; rate (P,) per pair."""
    u = R.uniform(np.asarray(keys, np.int64), _slot(_F_SWAP), max(len(pairs), 1))[:, :len(pairs)]
    return u < rate[None]


def swap_pairs(xy: np.ndarray, pairs: np.ndarray, swapped: np.ndarray) -> np.ndarray:
    """(N, K, 2) positions with each swapped pair's two rows exchanged; xy (N, K, 2), swapped (N, P)."""
    out = np.array(xy, np.float64, copy=True)
    for p, (i, j) in enumerate(pairs):
        m = swapped[:, p]
        out[m, i], out[m, j] = xy[m, j], xy[m, i]
    return out


def class_offsets(keys: np.ndarray, classes: np.ndarray, radii: Tuple[np.ndarray, np.ndarray, np.ndarray]
                  ) -> np.ndarray:
    """(N, K, 2) per-frame pixel offsets: radius uniform within the class's ring, direction uniform.

    classes (N, K) 0/1/2; radii (r_good, r_jitter, r_miss) (N, K) each: good in [0, r_good),
    jitter in [r_good, r_jitter), miss in [r_jitter, r_miss)."""
    keys = np.asarray(keys, np.int64)
    K = classes.shape[1]
    r1, r2, r3 = radii
    lo = np.choose(classes, [np.zeros_like(r1), r1, r2])
    hi = np.choose(classes, [r1, r2, r3])
    return _disc(R.uniform(keys, _slot(_F_RADIUS), K), R.uniform(keys, _slot(_F_ANGLE), K), lo, hi)


def group_absent(keys: np.ndarray, names: Sequence[str], face_prob: float, head_prob: float) -> np.ndarray:
    """(N, K) bool: keypoints of a group the sample's source does not give (face; neck and head)."""
    u = R.uniform(np.asarray(keys, np.int64), _slot(_F_SAMPLE) + 3, 2)
    face = np.array([t in FACE_TYPES for t in keypoint_types(names)])
    head = np.array([n in HEAD_NAMES for n in names])
    return ((u[:, :1] < face_prob) & face[None]) | ((u[:, 1:2] < head_prob) & head[None])


def confidence(keys: np.ndarray, distance: np.ndarray, s2: np.ndarray, sigmas: np.ndarray,
               factor: Sequence[float], noise_std: float) -> np.ndarray:
    """(N, K) detector-like scores in [0.01, 1]: the OKS of each keypoint's own error times a
    per-sample factor uniform in ``factor`` (lo, hi), plus N(0, noise_std) per keypoint.

    distance (N, K) pixels from the exact keypoint; s2 (N,); sigmas (K,)."""
    keys = np.asarray(keys, np.int64)
    K = distance.shape[1]
    u = R.uniform(keys, _slot(_F_SAMPLE) + 5, 1)
    a = factor[0] + (factor[1] - factor[0]) * u
    c = oks(distance, s2, sigmas) * a + noise_std * R.normal(keys, _slot(_F_CONF), K)
    return np.clip(c, 0.01, 1.0)


@dataclass
class DetectorNoise:
    """The recipe's result for a chunk and what it decided (for tests and diagnostics)."""
    keypoints: np.ndarray   # (N, K, 3) float32 x, y, confidence; missing: (0, 0, 0)
    classes: np.ndarray     # (N, K) int8 0 good, 1 jitter, 2 miss (before any keypoint went missing)
    swapped: np.ndarray     # (N, P) bool, pairs as flip_pairs(names)
    missing: np.ndarray     # (N, K) bool
    occluded: np.ndarray    # (N, K) bool, self_occlusion
    window: np.ndarray      # (N, 4) visible window, truncation_window
    bias: np.ndarray        # (N, K, 2) pixel bias of the sample's sequence
    area: np.ndarray        # (N,) s^2 pixels^2


def apply(keys: np.ndarray, sequence_keys: np.ndarray, target: np.ndarray, keypoints_3d: np.ndarray,
          joints_3d: np.ndarray, names: Sequence[str], keypoint_set: str, size: int, cfg) -> DetectorNoise:
    """Detector-like input keypoints for a chunk.

    keys (N,) sample keys, sequence_keys (N,) their sequences' keys (``synth.rng.sequence_key``),
    target (N, K, 2) exact crop pixels, keypoints_3d (N, K, 3) and joints_3d (N, 24, 3) camera
    frame metres, names (K,) keypoint names, keypoint_set its name (for the box ratio), size the
    crop side, cfg a ``synth.config.DetectorNoiseConfig``.
    """
    keys = np.asarray(keys, np.int64)
    target = np.asarray(target, np.float64)
    N, K = target.shape[:2]
    if K > MAX_KEYPOINTS:
        raise ValueError(f"detector noise supports up to {MAX_KEYPOINTS} keypoints, got {K}")
    types = keypoint_types(names)
    sig = oks_sigmas(names)
    s2 = person_area(target, BODY_BOX_OVER_KEYPOINT_BOX.get(keypoint_set, 1.0), cfg.area_factor)
    radii = tuple(ks_radius(ks, s2, sig) for ks in (cfg.good_ks, cfg.jitter_ks, cfg.miss_ks))
    occluded = self_occlusion(keypoints_3d, joints_3d)
    classes = sample_classes(keys, per_type(names, cfg.jitter_rate) * cfg.jitter_scale,
                             per_type(names, cfg.miss_rate) * cfg.miss_scale, occluded, cfg.occlusion_rate_factor)
    pairs = flip_pairs(names)
    swap_rate = np.array([float(cfg.swap_rate[types[i]]) for i, _ in pairs]) * cfg.swap_scale
    swapped = sample_swaps(keys, pairs, swap_rate)
    bias = sequence_bias(sequence_keys, K) * (cfg.bias * radii[0])[..., None]
    xy = swap_pairs(target, pairs, swapped) + bias + class_offsets(keys, classes, radii)
    window = crop_window(keys, target, size, cfg)
    # a heatmap's peak lies in the image: an error that would leave it ends at its border
    lo, hi = _float32_within(window[:, :2], window[:, 2:])
    xy = np.clip(xy, lo[:, None], hi[:, None])
    u = R.uniform(keys, _slot(_F_DROPOUT), K)
    u_occ = R.uniform(keys, _slot(_F_OCCLUDED), K)
    missing = (~inside_window(target, window) | group_absent(keys, names, cfg.face_absent_prob, cfg.head_absent_prob)
               | (u < cfg.dropout_prob) | (occluded & (u_occ < cfg.occlusion_missing_prob)))
    conf = confidence(keys, np.linalg.norm(xy - target, axis=-1), s2, sig, cfg.confidence_factor,
                      cfg.confidence_noise)
    conf = np.where(missing, 0.0, conf)
    xy = np.where(missing[..., None], 0.0, xy)
    out = np.concatenate([xy, conf[..., None]], axis=-1).astype(np.float32)
    clean = clean_samples(keys, cfg.clean_prob)
    if clean.any():  # exact, as a source of ground-truth 2D gives them: nothing decided above applies
        out[clean] = np.concatenate([target[clean], np.ones(target[clean].shape[:-1] + (1,))], -1)
        classes[clean], swapped[clean], missing[clean], bias[clean] = 0, False, False, 0.0
    return DetectorNoise(out, classes, swapped, missing, occluded, window, bias, s2)


def clean_samples(keys: np.ndarray, prob: float) -> np.ndarray:
    """(N,) bool: the samples of keys (N,) left exact (a share ``prob`` of them)."""
    return R.uniform(np.asarray(keys, np.int64), _slot(_F_SAMPLE) + 6, 1)[:, 0] < prob


def default_rates() -> Dict[str, Dict[str, float]]:
    """Pose2Mesh's per-type rates (``synthesize_pose``, more than 10 keypoints visible), extended
    to the types COCO lacks by the nearest COCO type: {"jitter": ..., "miss": ..., "swap": ...}."""
    jitter = {"nose": .10, "eye": .15, "ear": .15, "shoulder": .15, "elbow": .15, "wrist": .15, "hip": .20,
              "knee": .10, "ankle": .10, "torso": .20, "neck": .15, "head": .10, "foot": .10, "hand": .15}
    miss = {"nose": .02, "eye": .02, "ear": .02, "shoulder": .05, "elbow": .10, "wrist": .10, "hip": .10,
            "knee": .10, "ankle": .05, "torso": .10, "neck": .05, "head": .02, "foot": .05, "hand": .10}
    swap = {"nose": 0.0, "eye": .01, "ear": .01, "shoulder": .03, "elbow": .03, "wrist": .03, "hip": .06,
            "knee": .06, "ankle": .06, "torso": 0.0, "neck": 0.0, "head": 0.0, "foot": .06, "hand": .03}
    return {"jitter": jitter, "miss": miss, "swap": swap}
