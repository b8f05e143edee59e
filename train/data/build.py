"""Sources from the config: kind detection, construction, start-up checks.

Every source is opened (lazily: metadata only) at start-up, so a missing
path, an empty folder or a shard made with another body model fails before
the first training step, with the config key in the message.
"""
from __future__ import annotations

from pathlib import Path
from typing import Dict, List, Optional

from train.tasks.task import Task
from typed_config import ConfigError

from .augment import is_identity
from .config import DataConfig, SourceConfig
from .integrity import DataChecks
from .mixing import MixedDataset

__all__ = ["detect_kind", "build_source", "build_dataset"]


def detect_kind(path: str) -> str:
    """mocap (HDF5 shards without images) | images (shards with ``images``) | coco (person_keypoints json)
    | spin (the field's preprocessed .npz files, train/data/spin_npz.py)."""
    p = Path(path)
    if p.is_file() and p.suffix == ".json":
        return "coco"
    if p.is_file() and p.suffix == ".npz":
        return "spin"
    if p.is_dir():
        if any(p.glob("person_keypoints_*.json")) or any(p.glob("annotations/person_keypoints_*.json")):
            return "coco"
        shards = sorted(p.glob("*.h5")) + sorted(p.glob("*.hdf5"))
        if not shards:
            raise ConfigError(f"{path}: no HDF5 shards (*.h5) and no person_keypoints_*.json found")
        return "images" if _has_images(shards) else "mocap"
    if p.is_file() and p.suffix in (".h5", ".hdf5"):
        return "images" if _has_images([p]) else "mocap"
    raise ConfigError(f"{path}: cannot tell what kind of data this is (pass kind: mocap|images|coco|spin)")


def _has_images(shards: List[Path]) -> bool:
    """Whether the first readable shard holds images (unreadable ones are reported by the source's check)."""
    import h5py

    for shard in shards:
        try:
            with h5py.File(shard, "r") as f:
                return "images" in f
        except OSError:
            continue
    return False


def build_source(name: str, src: SourceConfig, data: DataConfig, task: Optional[Task], split: str,
                 checks: Optional[DataChecks] = None):
    """One source object (``__len__`` + ``get(index, rng)``) for ``split`` ('train' | 'val').

    ``data`` gives the defaults a source leaves open (augmentation, image size); ``task``
    what the network expects (None: the :class:`Task` defaults).  With ``checks``, bad
    files go there (the caller calls ``checks.finish()`` once all sources are built);
    without, the first bad file raises.
    """
    task = task if task is not None else Task()
    where = f"data.{split}.{name}"
    aug = src.augment if src.augment is not None else (data.augment if split == "train" else None)
    if aug is not None and is_identity(aug):
        aug = None
    flip_maps = task.flip_maps
    kind = src.kind
    if kind == "auto":
        if not src.path:
            raise ConfigError(f"{where}.path is empty")
        if not Path(src.path).exists():
            raise ConfigError(f"{where}.path: {src.path!r} does not exist")
        kind = detect_kind(src.path)
    try:
        if kind == "memory":
            from .memory import MemorySource, synthetic_keypoint_samples

            samples = synthetic_keypoint_samples(
                src.num_samples or 256, task.num_keypoints, task.num_joints, task.num_vertices, seed=src.seed)
            source = MemorySource(samples, name=name, augment=aug, flip_maps=flip_maps)
        elif kind == "mocap":
            from .shard_source import MocapSource

            source = MocapSource(src.path, name=name, augment=aug, flip_maps=flip_maps,
                                 clean_input=src.clean_input, max_samples=src.max_samples,
                                 expect=_expectations(task), checks=checks, where=where)
            source.vertex_index = task.vertex_index
        elif kind == "images":
            from .shard_source import ImageShardSource

            source = ImageShardSource(src.path, name=name, augment=aug, flip_maps=flip_maps,
                                      image_size=src.image_size or data.image_size,
                                      clean_input=src.clean_input, max_samples=src.max_samples,
                                      expect=_expectations(task), checks=checks, where=where)
        elif kind == "coco":
            from .coco import CocoKeypointSource

            source = CocoKeypointSource(src.path, name=name, augment=aug, flip_maps=flip_maps,
                                        image_size=src.image_size or data.image_size,
                                        max_samples=src.max_samples, checks=checks, where=where)
        elif kind == "spin":
            from .spin_npz import SpinNpzSource

            assets = task.assets
            source = SpinNpzSource(src.path, name=name, augment=aug, flip_maps=flip_maps,
                                   keypoint_names=assets.keypoint_names if assets is not None else None,
                                   joint_names=assets.joint_names if assets is not None else None,
                                   root_index=task.root_index, image_root=src.image_root,
                                   image_size=src.image_size or data.image_size, max_samples=src.max_samples)
        else:
            raise ConfigError(f"{where}.kind: unknown kind {kind!r}")
    except ConfigError:
        raise
    except (OSError, ValueError, KeyError) as e:
        raise ConfigError(f"{where} ({src.path}): {e}") from None
    if len(source) == 0:
        if checks is not None and checks.has_bad(where):
            checks.empty.append(where)  # every file bad: finish() names them
        else:
            raise ConfigError(f"{where} ({src.path}): no samples")
    source.kind = kind
    return source


def _expectations(task: Task) -> Dict:
    """What the network expects of the data (checked against each shard's metadata)."""
    return {k: getattr(task, k) for k in ("num_keypoints", "num_joints", "num_vertices", "body_sha256", "body_name")
            if getattr(task, k)}


def build_dataset(data: DataConfig, task: Optional[Task], split: str,
                  checks: Optional[DataChecks] = None) -> Optional[MixedDataset]:
    entries = getattr(data, split)
    if not entries:
        if split == "train":
            raise ConfigError("data.train: no training source given (use --data NAME=PATH[:WEIGHT])")
        return None
    names: List[str] = list(entries)
    sources = [build_source(n, entries[n], data, task, split, checks) for n in names]
    return MixedDataset(sources, names, [entries[n].weight for n in names])
