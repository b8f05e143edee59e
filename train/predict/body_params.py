"""Body-model parameters from the network's outputs: the mesh ``predict`` and ``eval`` report.

The network predicts joints and a coarse mesh (:mod:`train.model.xformer`); :class:`BodyFitter`
recovers the body model's pose and betas from the 24 joints and one coarse level (``predict``
and ``eval`` use the coarsest, the network's own vertex tokens: 54 vertices in
``keypoint_mocap``) with the per-part fits of :mod:`smpl_layer.body_fit`, then poses the body
model with them.  The network and its checkpoint are untouched: this runs after it.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from smpl_layer.body_fit import FitConfig, FitPlan, bone_axes, fit_body, twist_from_axis_angle

__all__ = ["BodyFitter", "BodyFit", "coarse_root_weights", "motion_twist_limits", "default_fit_config"]


@dataclass
class BodyFit:
    pose: np.ndarray       # (B, 3J) float32 axis-angle, root orientation in the camera frame
    betas: np.ndarray      # (B, S) float32
    pelvis: np.ndarray     # (B, 3) float32: the fitted body's pelvis in the targets' frame
    vertices: Optional[np.ndarray] = None  # (B, V, 3) float32 the layer's mesh, pelvis at the origin
    joints: Optional[np.ndarray] = None    # (B, J, 3) float32 the layer's joints, pelvis at the origin


def coarse_root_weights(hierarchy, root_row: np.ndarray, level: int) -> np.ndarray:
    """(sizes[level],) float64: the full-mesh pelvis regressor row ``root_row`` (V,) read through the
    up-sampling from ``level``, so a coarse mesh gives the pelvis its up-sampled mesh would."""
    w = np.asarray(root_row, np.float64)[None]
    for lvl in range(level):
        w = (hierarchy.upsampling_matrix(lvl).T.astype(np.float64) @ w.T).T
    return np.asarray(w)[0]


def motion_twist_limits(body, motion_path: Optional[str] = None, split: str = "train", max_frames: int = 20000,
                        quantiles=(0.5, 99.5), margin_deg: float = 10.0) -> np.ndarray:
    """(J, 2) degrees: each joint's twist range in a motion set's ``split`` clips (default: the shipped
    CMU set's training clips), its ``quantiles`` widened by ``margin_deg``; (-180, 180) for joints
    without a twist axis.  A sample of ``max_frames`` frames, always the same."""
    from synth.motion.motion_file import read_motion_set
    from train.tasks.task_assets import shipped_motion_set, split_frames

    ms = read_motion_set(motion_path) if motion_path else shipped_motion_set()
    rows = split_frames(ms, split)
    if rows.size > max_frames:
        rows = np.sort(np.random.default_rng(0).choice(rows, max_frames, replace=False))
    J = body.num_joints
    aa = ms.pose[rows].astype(np.float64).reshape(-1, J, 3)
    jt = np.asarray(body.J_regressor, np.float64) @ np.asarray(body.v_template, np.float64)
    axes = bone_axes(jt, np.asarray(body.parents))
    tw = np.degrees(twist_from_axis_angle(aa, axes))
    lim = np.stack([np.percentile(tw, quantiles[0], 0) - margin_deg,
                    np.percentile(tw, quantiles[1], 0) + margin_deg], 1)
    lim = np.clip(lim, -180.0, 180.0)
    lim[~np.any(axes != 0, axis=1)] = (-180.0, 180.0)
    return lim


def default_fit_config(body) -> FitConfig:
    """The fit ``predict`` and ``eval`` use: twists limited to the shipped motion set's (SMPL-24 bodies)."""
    if body.num_joints != 24:
        return FitConfig()
    return FitConfig(twist_limits=tuple(map(tuple, motion_twist_limits(body).tolist())))


class BodyFitter:
    """Fits against one body model and one level of one mesh hierarchy (constants built once)."""

    def __init__(self, body, hierarchy, level: int, config: Optional[FitConfig] = None):
        if not 0 <= level < hierarchy.num_levels:
            raise ValueError(f"fit level {level} outside the hierarchy's {hierarchy.num_levels} levels")
        self.body, self.level = body, int(level)
        self.plan = FitPlan(body, hierarchy.select_full[level], config or default_fit_config(body))

    def fit(self, joints: np.ndarray, coarse: np.ndarray) -> BodyFit:
        """joints (B, J, 3) and the level's vertices (B, n, 3) in one frame -> pose, betas, pelvis."""
        pose, betas, pelvis = fit_body(self.plan, joints, coarse)
        return BodyFit(pose.astype(np.float32), betas.astype(np.float32), pelvis.astype(np.float32))

    def pose_body(self, fit: BodyFit) -> BodyFit:
        """The layer's mesh and joints for the fit, pelvis (joint 0) at the origin, filled in."""
        out = self.body(fit.pose, fit.betas)
        root = out.joints[:, :1]
        fit.vertices = np.subtract(out.vertices, root, out=out.vertices)
        fit.joints = out.joints - root
        return fit

    def __call__(self, joints: np.ndarray, coarse: np.ndarray) -> BodyFit:
        return self.pose_body(self.fit(joints, coarse))
