"""The XFormer network (Qian et al., IJCAI 2023): modules, configurations and a builder.

    from train.model import BodyAssets, build_model
    assets = BodyAssets.from_body_model(BodyModel.load("open"))
    model = build_model("small", assets)          # or "large", "keypoint-only"
    out = model(images)                           # XFormerOutput
    fast = fast_inference(model)                  # the same outputs, faster on CPU (inference only)
"""
from __future__ import annotations

from dataclasses import replace
from typing import Optional, Union

from .assets import COCO17_EDGES, COCO17_NAMES, H36M14_FROM_SMPL24, BodyAssets, synthetic_body_assets
from .config import CONFIG_NAMES, XFormerConfig, get_config, keypoint_only, large, small
from .inference import fast_inference
from .mesh_hierarchy import HierarchyConfig, MeshHierarchy, compute_mesh_hierarchy
from .mobilenetv3 import MobileNetV3, load_torchvision_state_dict
from .transfer import keypoint_state_dict, load_keypoint_state_dict
from .xformer import BranchOutput, KeypointInference, XFormer, XFormerInference, XFormerOutput

__all__ = [
    "BodyAssets", "COCO17_EDGES", "COCO17_NAMES", "H36M14_FROM_SMPL24", "synthetic_body_assets",
    "CONFIG_NAMES", "XFormerConfig", "get_config", "keypoint_only", "large", "small",
    "HierarchyConfig", "MeshHierarchy", "compute_mesh_hierarchy", "hierarchy_for",
    "MobileNetV3", "load_torchvision_state_dict",
    "keypoint_state_dict", "load_keypoint_state_dict",
    "BranchOutput", "KeypointInference", "XFormer", "XFormerInference", "XFormerOutput",
    "build_model", "fast_inference",
]


def hierarchy_for(cfg: XFormerConfig, assets: BodyAssets) -> MeshHierarchy:
    """The mesh hierarchy ``cfg`` asks for, computed in memory (``train.tasks.hierarchy_cache`` keeps it on disk)."""
    hcfg = HierarchyConfig(counts=cfg.mesh_sizes) if cfg.mesh_sizes else None
    return compute_mesh_hierarchy(assets.template_vertices, assets.faces, hcfg)


def build_model(
    config: Union[str, XFormerConfig],
    assets: BodyAssets,
    hierarchy: Optional[MeshHierarchy] = None,
    **overrides,
) -> XFormer:
    """Build an XFormer for ``assets``; the mesh hierarchy is computed if not given."""
    cfg = get_config(config) if isinstance(config, str) else config
    if overrides:
        cfg = replace(cfg, **overrides)
    return XFormer(cfg, assets, hierarchy if hierarchy is not None else hierarchy_for(cfg, assets))
