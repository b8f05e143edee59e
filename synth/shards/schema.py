"""The keypoint-shard schema: format, names, attributes, datasets and their shapes (docs/shard_format.md).

The one list of what a shard holds: the writer creates these datasets, and the start-up
scan (``synth.shards.check``) and the full audit (``synth.shards.verify``) check them
against :func:`expected_shape`.
"""
import os
import re
from typing import Optional, Tuple, Union

from .masks import packed_width

#: a file or folder name
PathLike = Union[str, "os.PathLike[str]"]

SCHEMA_VERSION = 1
FORMAT = "xformer-mocap/keypoint-shard"
SHARD_PATTERN = "shard-{:05d}.h5"
SHARD_RE = re.compile(r"shard-\d{5}\.h5")  # a shard's file name (``re.fullmatch``)
MANIFEST = "manifest.json"
GENDER_CODES = {"neutral": 0, "male": 1, "female": 2}  # the stored ``gender`` int8 codes

# name -> (dtype, shape after N; "K" keypoints, "V" vertices, "H"/"W8" mask rows/bytes: expected_shape)
DATASETS = {
    "keypoints_2d": ("float32", ("K", 3)),
    "keypoints_2d_target": ("float32", ("K", 2)),
    "keypoints_3d": ("float32", ("K", 3)),
    "joints_3d": ("float32", (24, 3)),
    "camera": ("float32", (3,)),
    "pose": ("float32", (72,)),
    "betas": ("float32", (10,)),
    "global_rotation": ("float32", (3,)),
    "trans": ("float32", (3,)),
    "source_id": ("int32", ()),
    "frame_index": ("int32", ()),
    "seed": ("int64", ()),
    "gender": ("int8", ()),
}
OPTIONAL = {
    "vertices": ("float16|float32", ("V", 3)),
    "silhouette": ("uint8", ("H", "W8")),
    "images": ("vlen uint8", ()),
    "keypoint_visibility": ("uint8", ("K",)),   # image shards: COCO codes 0/1/2 (docs/image_shards.md)
}
REQUIRED_ATTRS = ("schema_version", "format", "package_version", "body_model", "body_model_sha256", "keypoint_set",
                  "keypoint_names", "joint_names", "crop_size", "config", "config_hash", "plan_hash", "seed",
                  "shard_index", "num_shards", "first_sample", "num_samples", "total_samples")


def shard_name(index: int) -> str:
    return SHARD_PATTERN.format(index)


def expected_shape(name: str, num_samples: int, num_keypoints: int, num_vertices: Optional[int] = None,
                   crop_size: Optional[int] = None) -> Optional[Tuple[Optional[int], ...]]:
    """The shape of dataset ``name`` in a shard of ``num_samples`` samples (None: not a schema dataset).

    ``num_vertices``, ``crop_size``: for ``vertices`` and ``silhouette`` (a dimension left
    None when not given); the shard's keypoint count K comes from its ``keypoint_names``."""
    spec = DATASETS.get(name) or OPTIONAL.get(name)
    if spec is None:
        return None
    dims = {"K": num_keypoints, "V": num_vertices, "H": crop_size,
            "W8": None if crop_size is None else packed_width(crop_size)}
    return (int(num_samples),) + tuple(dims[t] if isinstance(t, str) else t for t in spec[1])
