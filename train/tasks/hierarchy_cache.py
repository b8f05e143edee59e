"""Mesh hierarchies kept on disk, so that a run does not rebuild them (a few seconds on the open body).

:mod:`train.model.mesh_hierarchy` computes a hierarchy from arrays; this module
stores it as ``<cache dir>/mesh_hierarchy/<key>.npz``, where the key is the
hierarchy's SHA-256 of (faces, template vertices, build parameters).  The cache
dir is ``$XFORMER_CACHE_DIR`` if set, otherwise ``$XDG_CACHE_HOME/xformer-mocap``
(``~/.cache/xformer-mocap``); pass ``cache_dir=`` to override or ``cache=False``
to skip the disk entirely.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Optional, Union

import numpy as np

from synth.atomic_io import atomic_open
from train.model.mesh_hierarchy import (
    HierarchyConfig,
    MeshHierarchy,
    check_mesh,
    check_posed,
    check_skin_weights,
    compute_mesh_hierarchy,
    hierarchy_key,
)

__all__ = [
    "HierarchyConfig",
    "MeshHierarchy",
    "build_mesh_hierarchy",
    "default_cache_dir",
    "load_hierarchy",
    "save_hierarchy",
]


def default_cache_dir() -> Path:
    """``$XFORMER_CACHE_DIR``, else ``$XDG_CACHE_HOME/xformer-mocap``, else ``~/.cache/xformer-mocap``."""
    env = os.environ.get("XFORMER_CACHE_DIR")
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(xdg) / "xformer-mocap"


def save_hierarchy(hierarchy: MeshHierarchy, path: Union[str, Path]) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(path) as f:  # a killed writer never leaves a truncated cache entry
        np.savez(f, **hierarchy.to_arrays())


def load_hierarchy(path: Union[str, Path]) -> MeshHierarchy:
    with np.load(path, allow_pickle=False) as z:
        return MeshHierarchy.from_arrays(z)


def build_mesh_hierarchy(
    vertices,
    faces,
    config: Optional[HierarchyConfig] = None,
    cache: bool = True,
    cache_dir: Optional[Union[str, Path]] = None,
    skin_weights=None,
    posed=None,
) -> MeshHierarchy:
    """Build (or load from the cache) the hierarchy of a mesh given its template vertices and faces
    (and skinning weights (V, J) and posed meshes (P, V, 3): up-sampling within the body's parts,
    fitted on posed bodies)."""
    if not cache:
        return compute_mesh_hierarchy(vertices, faces, config, skin_weights, posed)
    cfg = config or HierarchyConfig()
    vertices, faces = check_mesh(vertices, faces)
    skin_weights = check_skin_weights(skin_weights, vertices.shape[0])
    posed = check_posed(posed, vertices.shape[0], skin_weights)
    key = hierarchy_key(vertices, faces, cfg, skin_weights, posed)
    root = Path(cache_dir).expanduser() if cache_dir is not None else default_cache_dir()
    path = root / "mesh_hierarchy" / f"{key}.npz"
    if path.exists():
        try:
            h = load_hierarchy(path)
            if h.key == key and h.sizes[0] == vertices.shape[0]:
                return h
        except Exception:  # corrupt/old entry: rebuild below
            pass
    h = compute_mesh_hierarchy(vertices, faces, cfg, skin_weights, posed)
    try:
        save_hierarchy(h, path)
    except OSError:  # read-only cache dir: the hierarchy is still usable
        pass
    return h
