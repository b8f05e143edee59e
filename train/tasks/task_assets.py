"""The body model a task is built from, read once: its arrays for the network and its left/right maps.

The network only ever gets tensors (:class:`train.model.BodyAssets`); the file is read here.
"""
from __future__ import annotations

import functools
from typing import Dict

from smpl_layer.keypoints import COCO17_FLIP, SMPL24_FLIP, flip_permutation_from_names
from train.config import ConfigError
from train.data.augment import FlipMaps, vertex_mirror_map

__all__ = ["load_body", "body_and_assets", "flip_maps_for", "hierarchy_bodies", "body_hierarchy", "split_frames",
           "shipped_motion_set"]

#: posed bodies the mesh hierarchy's up-sampling is fitted on: frames of the shipped motion set's training
#: clips (32 left a 32-35 mm worst vertex over 400 held-out poses at the 431 level, 96 under 29 mm)
HIERARCHY_POSES = 96


def load_body(name: str):
    from smpl_layer import BodyModel, BodyModelError

    try:
        return BodyModel.load(name)
    except (BodyModelError, OSError, ValueError) as e:
        raise ConfigError(f"model.body_model: cannot load {name!r}: {e}") from None


def body_and_assets(spec: Dict, body=None):
    """(body model, keypoint set name, BodyAssets) of a spec; config errors name the key."""
    from train.model import BodyAssets

    body = body if body is not None else load_body(spec.get("body_model", "open"))
    kset = spec.get("keypoint_set", "coco17")
    try:
        return body, kset, BodyAssets.from_body_model(body, kset)
    except (KeyError, ValueError) as e:
        raise ConfigError(f"model.keypoint_set {kset!r}: {e}") from None


def flip_maps_for(assets, keypoint_set: str) -> FlipMaps:
    """Left/right permutations of the keypoints and joints, and the template's vertex mirror map."""
    kn = assets.keypoint_names or []
    kperm = COCO17_FLIP if keypoint_set == "coco17" else (flip_permutation_from_names(kn) if kn else None)
    jn = assets.joint_names or []
    if jn:
        jperm = flip_permutation_from_names(jn)
    elif assets.num_joints == 24:
        jperm = SMPL24_FLIP
    else:
        jperm = None
    vmap = vertex_mirror_map(assets.template_vertices.numpy())
    return FlipMaps(kperm, jperm, vmap)


@functools.lru_cache(maxsize=4)
def shipped_motion_set(kind: str = "cmu"):
    """The motion set shipped for ``kind`` (:data:`synth.motion.motion_file.SHIPPED`), read once per process."""
    from synth.motion.motion_file import SHIPPED, read_motion_set

    return read_motion_set(SHIPPED[kind])


def split_frames(motion_set, split: str):
    """(n,) int64 frame rows of a :class:`synth.motion.motion_file.MotionSet`'s clips of ``split``."""
    import numpy as np

    ms = motion_set
    rows = [np.arange(ms.offsets[c], ms.offsets[c + 1]) for c, sp in enumerate(ms.split) if sp == split]
    return np.concatenate(rows) if rows else np.zeros(0, np.int64)


def hierarchy_bodies(body, num: int = HIERARCHY_POSES, seed: int = 1):
    """(num, V, 3) float32: the body posed by ``num`` frames of the shipped CMU set's training clips
    (betas 0), always the same frames; None for a body model other than SMPL's 24 joints."""
    import numpy as np

    if body.num_joints != 24:
        return None
    ms = shipped_motion_set()
    rows = split_frames(ms, "train")
    pick = np.sort(np.random.default_rng(seed).choice(rows, min(num, rows.size), replace=False))
    return body(ms.pose[pick].astype(np.float32)).vertices


def body_hierarchy(body, assets, mesh_sizes):
    """The mesh hierarchy of a task's body: up-sampling within the body's parts, fitted on posed
    bodies (:func:`train.model.mesh_hierarchy.body_hierarchy_config`), cached on disk."""
    from train.model.mesh_hierarchy import body_hierarchy_config
    from train.tasks.hierarchy_cache import build_mesh_hierarchy

    return build_mesh_hierarchy(assets.template_vertices, assets.faces, body_hierarchy_config(mesh_sizes or ()),
                                skin_weights=body.weights, posed=hierarchy_bodies(body))
