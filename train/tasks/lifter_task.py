"""The MLP lifter (:mod:`train.model.lifter`) as a trainer task: the peer of the keypoint branch.

It is trained by the same trainer, on the same batches, with the joint term of
:class:`train.model.losses.XFormerLoss` (L1 on root-aligned 3D joints, weight
``loss.weights.joints``), checkpointed and evaluated like every task.  It has no
mesh and no camera: ``predictions`` give joints only (no PVE).
"""
from __future__ import annotations

from typing import Dict

import torch

from train.config import LIFTER_NAMES
from train.model.lifter import LifterConfig, MLPLifter
from train.model.losses import LossWeights, masked_l1, root_align
from train.tasks.task import Task
from train.tasks.task_assets import body_and_assets, flip_maps_for
from typed_config import from_dict

__all__ = ["LifterTask", "LIFTER_NAMES"]


class LifterTask(Task):
    def __init__(self, spec: Dict, body=None):
        self.spec = dict(spec)
        body, kset, assets = body_and_assets(spec, body)
        self.cfg = from_dict(LifterConfig, spec.get("lifter") or {}, "model.lifter")
        self.joint_weight = from_dict(LossWeights, spec.get("loss_weights") or {}, "loss.weights").joints
        self.root_index = assets.root_index
        self.model = MLPLifter(self.cfg, assets.num_keypoints, assets.num_joints, self.root_index)
        self.num_joints, self.num_keypoints = assets.num_joints, assets.num_keypoints
        self.num_vertices = 0  # no mesh: the data pipeline need not read vertices
        self.body_name = getattr(body, "name", "")
        self.body_sha256 = getattr(body, "sha256", "")
        self.flip_maps = flip_maps_for(assets, kset)

    def forward(self, model, batch):
        kp = batch["keypoints_2d"]
        return model(kp[..., :2], kp[..., 2])

    def loss(self, joints, batch):
        gt = batch["joints_3d"].to(joints.dtype)
        # NaN joints carry no label (the field's npz files): masked like absent samples
        vis = batch["has_3d"][:, None].to(joints.dtype) * torch.isfinite(gt).all(-1).to(joints.dtype)
        gt = root_align(gt, self.root_index)
        lj = masked_l1(joints, gt, vis)
        return self.joint_weight * lj, {"kp/joints": lj}

    def predictions(self, joints):
        return {"kp": {"joints": joints, "vertices": None}}
