"""Body-model parameters from the network's outputs: the mesh ``predict`` and ``eval`` report.

The network predicts joints and a coarse mesh (:mod:`train.model.xformer`); :class:`BodyFitter`
recovers the body model's pose and betas from the 24 joints and one coarse level (the
216-vertex level of ``keypoint_mocap`` by default) with the per-part fits of
:mod:`smpl_layer.body_fit`, then poses the body model with them.  The network and its
checkpoint are untouched: this runs after it.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from smpl_layer.body_fit import FitConfig, FitPlan, fit_body

__all__ = ["BodyFitter", "BodyFit", "coarse_root_weights"]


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


class BodyFitter:
    """Fits against one body model and one level of one mesh hierarchy (constants built once)."""

    def __init__(self, body, hierarchy, level: int = 1, config: FitConfig = FitConfig()):
        if not 0 <= level < hierarchy.num_levels:
            raise ValueError(f"fit level {level} outside the hierarchy's {hierarchy.num_levels} levels")
        self.body, self.level = body, int(level)
        self.plan = FitPlan(body, hierarchy.select_full[level], config)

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
