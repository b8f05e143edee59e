"""One chunk of samples: body parameters in, every stored array out (the paper's recipe).

1. canonical orientation: the root's heading is removed and the y-up body is turned
   to face the camera (``geometry.canonical_transform``); the random rotation
   R = Rz(roll) Rx(pitch) Ry(yaw) about the camera axes follows, both applied about
   the pelvis with ``smpl_layer.rotate_about_pelvis`` so pose and mesh agree;
2. forward the body: joints + keypoints (only the regressor's vertices are skinned)
   or the full mesh when vertices are stored or rendered; everything root-relative
   (``trans = -J0`` puts the pelvis at the origin exactly);
3. orthographic crop camera fitted to the keypoints' box, then the crop-level
   similarity jitter applied to the camera, so targets follow exactly;
4. corruption of the input keypoints only (``noise.model``): the Gaussian noise,
   outliers and dropout of ``recipe.detector_noise``, or the detector-like errors of
   ``synth.detector_noise`` (which also reads the posed body's depth order).
"""
from typing import Dict, Optional, Tuple

import numpy as np

from smpl_layer import BodyModel, rotate_about_pelvis
from smpl_layer.rotations import axis_angle_to_matrix

from . import detector_noise, recipe
from .bodies import Bodies
from .config import GenerateConfig
from .geometry import camera_rotation, canonical_transform

NUM_BETAS = 10  # stored betas per sample (zero-padded when a model has fewer)
_TAG_BETAS = 0xBE7A


def sequence_betas(seed: int, seq_index: int, std: float, clip: float, n: int = NUM_BETAS) -> np.ndarray:
    """Shape of one sampled 'person' per sequence: (n,) float32, N(0, std) clipped to +-clip."""
    g = np.random.default_rng(np.random.SeedSequence([int(seed), _TAG_BETAS, int(seq_index)]))
    return np.clip(g.normal(0.0, std, n), -clip, clip).astype(np.float32)


def _forward(model: BodyModel, kset_name: str, pose: np.ndarray, betas: np.ndarray, trans: np.ndarray,
             with_vertices: bool, vertices_out: Optional[np.ndarray] = None
             ) -> Tuple[np.ndarray, np.ndarray, Optional[np.ndarray]]:
    """(keypoints (B,K,3), joints (B,J,3), vertices (B,V,3) or None), float32, root-relative.

    pose (B, 72) axis-angle, betas (B, n), trans (B, 3); without vertices only the keypoint
    regressor's vertices are skinned; vertices_out: see ``BodyModel.__call__``."""
    out = model(pose, betas, trans, return_vertices=with_vertices, keypoint_set=kset_name,
                vertices_out=vertices_out)
    kp, joints, verts = out.keypoints, out.joints, out.vertices
    # trans = -J0 puts the pelvis at the origin, in float32 exactly: f32(J0) + -f32(J0) = 0.
    # Subtract it anyway should a model round differently (a no-op pass skipped otherwise).
    pelvis = joints[:, :1].copy()
    if np.any(pelvis != 0):
        kp = kp - pelvis
        joints = joints - pelvis
        if verts is not None:
            verts -= pelvis
    return kp, joints, verts


def make_samples(bodies: Bodies, pose_world: np.ndarray, trans_world: np.ndarray, betas: np.ndarray,
                 genders: np.ndarray, keys: np.ndarray, cfg: GenerateConfig,
                 vertices_out: Optional[np.ndarray] = None,
                 sequence_keys: Optional[np.ndarray] = None) -> Dict[str, np.ndarray]:
    """Samples of a chunk.

    bodies: synth.bodies.Bodies; pose_world (B, 72) y-up world axis-angle, trans_world
    (B, 3), betas (B, NUM_BETAS) float32, genders (B,) str, keys (B,) int64 sample keys,
    cfg: GenerateConfig; sequence_keys (B,) int64 keys of the samples' motion sequences
    (``synth.rng.sequence_key``), read by the detector noise's per-sequence bias (None:
    each sample its own sequence). Returns a dict of arrays named as the shard datasets, plus
    ``vertices`` float32 when the config needs the mesh: written into ``vertices_out`` when
    given (a (B, V, 3) float32 C-contiguous array the caller reuses chunk after chunk).
    """
    B = pose_world.shape[0]
    rc, cc, jc = cfg.rotation, cfg.crop, cfg.jitter
    angles = recipe.sample_angles(keys, rc.roll_deg, rc.pitch_deg, rc.yaw_deg)
    R_aug = camera_rotation(angles[:, 0], angles[:, 1], angles[:, 2])
    G = R_aug @ canonical_transform(axis_angle_to_matrix(pose_world[:, :3].astype(np.float64)))
    K = len(bodies.neutral.keypoint_set(bodies.keypoints).names)
    kp = np.empty((B, K, 3), np.float32)
    joints = np.empty((B, 24, 3), np.float32)
    verts = None
    pose = pose_world.astype(np.float32).copy()
    trans = np.empty((B, 3), np.float32)
    genders = np.asarray(genders)
    for g in np.unique(genders):
        m = np.nonzero(genders == g)[0]
        model = bodies.for_gender(g)
        nb = min(NUM_BETAS, model.num_betas)
        b = betas[m, :nb]
        root, _ = rotate_about_pelvis(model, pose_world[m, :3], trans_world[m], G[m], b)
        pose[m, :3] = root
        # the pelvis of a posed body sits at J0 + trans whatever the pose: trans = -J0 centres it
        trans[m] = -model.rest_joints(b)[:, 0].astype(np.float32)
        # a model's rows of the chunk as one run (one model for the chunk, or one per sequence of
        # a mixed-gender chunk): its mesh lands in place in the caller's buffer, with no copy
        run = vertices_out is not None and m[-1] - m[0] + 1 == len(m)
        dst = vertices_out[m[0]:m[-1] + 1] if run else None
        k_, j_, v_ = _forward(model, bodies.keypoints, pose[m], b, trans[m], cfg.needs_vertices, dst)
        kp[m], joints[m] = k_, j_
        if v_ is not None:
            if len(m) == B and dst is None:  # one model and no buffer: the call's own array
                verts = v_
            else:
                if verts is None:
                    verts = vertices_out if vertices_out is not None else np.empty((B,) + v_.shape[1:], np.float32)
                if dst is None:
                    verts[m] = v_
    cam = recipe.fit_camera(kp, cc.size, cc.margin)
    a, d = recipe.sample_similarity(keys, jc.scale, jc.shift_px)
    camera = recipe.apply_similarity_to_camera(cam, a, d, cc.size).astype(np.float32)
    target = recipe.project(kp, camera).astype(np.float32)
    inputs = input_keypoints(keys, keys if sequence_keys is None else sequence_keys, target, kp, joints,
                             bodies, cfg)
    out = {
        "keypoints_2d": inputs, "keypoints_2d_target": target, "keypoints_3d": kp, "joints_3d": joints,
        "camera": camera, "pose": pose, "betas": betas.astype(np.float32), "global_rotation": angles.astype(np.float32),
        "trans": trans, "seed": keys.astype(np.int64),
    }
    if verts is not None:
        out["vertices"] = verts
    return out



def input_keypoints(keys: np.ndarray, sequence_keys: np.ndarray, target: np.ndarray, keypoints_3d: np.ndarray,
                    joints_3d: np.ndarray, bodies: Bodies, cfg: GenerateConfig) -> np.ndarray:
    """(B, K, 3) float32 input keypoints (crop pixels, confidence; missing: 0, 0, 0) by ``noise.model``.

    keys, sequence_keys (B,); target (B, K, 2) exact crop pixels; keypoints_3d (B, K, 3),
    joints_3d (B, 24, 3) root-relative camera frame."""
    nc = cfg.noise
    if nc.model == "detector":
        names = bodies.neutral.keypoint_set(bodies.keypoints).names
        return detector_noise.apply(keys, sequence_keys, target, keypoints_3d, joints_3d, names, bodies.keypoints,
                                    cfg.crop.size, nc.detector).keypoints
    if nc.model == "none":
        return np.concatenate([target, np.ones(target.shape[:2] + (1,))], axis=2).astype(np.float32)
    return recipe.detector_noise(keys, target, nc.std_px, nc.per_keypoint, nc.outlier_prob, nc.outlier_px,
                                 nc.dropout_prob)
