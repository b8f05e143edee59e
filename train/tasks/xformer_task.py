"""The XFormer network (train/model) bound to the trainer: its inputs, its losses, its predictions.

Built from a model spec (:mod:`train.tasks.spec`): ``spec["xformer"]`` is the full
:class:`train.model.XFormerConfig` and ``spec["loss_weights"]`` the
:class:`train.model.losses.LossWeights`, both as stored in the checkpoint.
"""
from __future__ import annotations

from typing import Dict, Optional

import numpy as np
import torch

from train.model import XFormer, XFormerConfig
from train.model.losses import LossWeights, Targets, XFormerLoss
from train.tasks.task import Task
from train.tasks.task_assets import body_and_assets, body_hierarchy, flip_maps_for
from typed_config import from_dict

__all__ = ["XFormerTask"]


class XFormerTask(Task):
    """XFormer (full or keypoint-only) + XFormerLoss, fed from trainer batches."""

    def __init__(self, spec: Dict, body=None):
        self.spec = dict(spec)
        body, kset, assets = body_and_assets(spec, body)
        xcfg = from_dict(XFormerConfig, spec.get("xformer") or {}, "model.xformer")
        weights = from_dict(LossWeights, spec.get("loss_weights") or {}, "loss.weights")
        hierarchy = body_hierarchy(body, assets, xcfg.mesh_sizes)
        self.assets, self.hierarchy, self.xcfg = assets, hierarchy, xcfg
        self.model = XFormer(xcfg, assets, hierarchy)
        self.loss_fn = XFormerLoss.from_assets(assets, hierarchy, weights)
        idx = self.loss_fn.vertex_targets()
        self.vertex_index = np.arange(assets.num_vertices) if idx is None else idx.numpy()
        self.root_index = assets.root_index
        self.ddp_find_unused = bool(xcfg.use_image)
        self.decoded_input_prob = float(spec.get("decoded_input_prob", 0.0))
        self.eval_decoded_input = False
        self.body = body  # the body model the network was trained on: predict poses it (train.predict.body_params)
        self.body_name = getattr(body, "name", "")
        self.body_sha256 = getattr(body, "sha256", "")
        self.num_vertices = assets.num_vertices
        self.num_joints = assets.num_joints
        self.num_keypoints = assets.num_keypoints
        self.flip_maps = flip_maps_for(assets, kset)

    def to(self, device):
        self.model.to(device)
        self.loss_fn.to(device)
        return self

    def forward(self, model, batch, branch_meshes: bool = True, full_mesh: Optional[bool] = None):
        """The network on a batch; ``branch_meshes=False``: only the fused full mesh (inference);
        ``full_mesh=False``: no full mesh at all (only the coarse levels; default: unless training
        with a loss that reads only those)."""
        kp = batch["keypoints_2d"]
        has_image = batch["has_image"] > 0
        images = batch.get("image") if self.xcfg.use_image and bool(has_image.any()) else None
        if images is None:
            has_image = torch.zeros_like(has_image)
        use_dec = None
        if images is not None and self.decoded_input_prob > 0 and model.training:
            g = torch.rand(has_image.shape, device=kp.device)  # global torch RNG: checkpointed
            use_dec = g < self.decoded_input_prob
        elif images is not None and self.eval_decoded_input and not model.training:
            use_dec = has_image  # inference from the image alone: decoded keypoints feed the keypoint branch
        return model(images=images, keypoints=kp[..., :2], keypoint_confidence=kp[..., 2],
                     has_image=has_image, use_decoded_keypoints=use_dec,
                     full_mesh=(not model.training or self.loss_fn.needs_full_mesh) if full_mesh is None else full_mesh,
                     branch_meshes=branch_meshes)

    def targets(self, batch):
        t = Targets()
        if "keypoints_2d_target" in batch:
            t.keypoints2d = batch["keypoints_2d_target"]
            t.keypoints2d_vis = batch["keypoint_visibility"] * batch["has_2d"][:, None]
        if "joints_3d" in batch:
            t.joints3d = batch["joints_3d"]
            # NaN rows are joints without a label (the field's npz files): masked like absent samples
            labelled = torch.isfinite(batch["joints_3d"]).all(-1).to(batch["has_3d"].dtype)
            t.joints3d_vis = batch["has_3d"][:, None] * labelled
        if "vertices" in batch:
            t.vertices = batch["vertices"]
            t.has_vertices = batch["has_vertices"]
        return t

    def loss(self, out, batch):
        total, terms = self.loss_fn(out, self.targets(batch))
        terms = {k: v for k, v in terms.items() if k != "total"}
        if out.consistency:  # diagnostic (not optimised): how well the switch MLP imitates F_kp^MHA
            with torch.no_grad():
                num = sum(((a - b) ** 2).mean() for a, b in out.consistency)
                den = sum((a ** 2).mean() for a, _ in out.consistency)
                terms["diag/cons_relative"] = num / den.clamp_min(1e-12)
        return total, terms

    def predictions(self, out):
        # PVE is pelvis-aligned on each mesh's own regressed pelvis (the field's convention), so it
        # measures the mesh, not where the joint head put the root
        w = self.assets.joint_regressor[self.root_index].to(out.joints.device)
        surface = self._surface(out.joints.device)
        preds = {"kp": {"joints": out.kp.joints, "vertices": out.kp.full_vertices, "root_weights": w, **surface}}
        if out.img is not None:
            preds["img"] = {"joints": out.img.joints, "vertices": out.img.full_vertices,
                            "rows": out.has_image, "root_weights": w, **surface}
        preds["fused"] = {"joints": out.joints, "vertices": out.vertices, "root_weights": w, **surface}
        body = self.body_predictions(out)
        if body is not None:
            preds["body"] = {**body, "root_weights": w, **surface}
        return preds

    def _surface(self, device):
        """The mesh's faces and edges, for the surface metrics of :mod:`train.evaluation.evaluate`."""
        if getattr(self, "_edges", None) is None:
            from train.evaluation.metrics import mesh_edges

            self._edges = mesh_edges(self.assets.faces)
        return {"faces": self.assets.faces.to(device), "edges": self._edges.to(device)}

    def body_predictions(self, out):
        """{"joints", "vertices"} of the body model fitted to the fused joints and coarse mesh
        (:mod:`train.predict.body_params`; what ``xformer predict`` writes), pelvis at the origin; None
        without a body model or without that coarse level in ``out``."""
        from train.predict.body_params import coarse_root_weights
        from train.predict.persons import body_fitter, fused_level, recenter

        fitter = body_fitter(self) if self.body is not None else None
        if fitter is None or out.kp.vertices[fitter.level] is None:
            return None
        root_w = coarse_root_weights(self.hierarchy, self.assets.joint_regressor[self.root_index].numpy(),
                                     fitter.level)
        coarse = fused_level(out, fitter.level, float(self.xcfg.fusion_lambda)).float().cpu().numpy()
        j, v, _ = recenter(out.joints.float().cpu().numpy(), coarse, out.camera.float().cpu().numpy(),
                           self.root_index, root_w)
        fit = fitter.pose_body(fitter.fit(j, v))
        dev = out.joints.device
        return {"joints": torch.from_numpy(fit.joints).to(dev), "vertices": torch.from_numpy(fit.vertices).to(dev)}
