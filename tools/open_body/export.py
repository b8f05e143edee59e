"""Writing the SMPL-layout ``.npz`` and its metadata record."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from synth.atomic_io import atomic_open

LICENCE = (
    "Derived from the anny package (NAVER Corp.): code Apache-2.0, MakeHuman assets CC0 1.0. "
    "Only data shipped in anny's wheel was used (no SMPL/SMPL-X correspondence downloads). "
    "This model file: Apache-2.0 / CC0 as its sources; see LICENSE-open-body.txt."
)

DTYPES = {
    "v_template": np.float32, "shapedirs": np.float32, "J_regressor": np.float32,
    "weights": np.float32, "kintree_table": np.int64, "f": np.int32,
    "kp_coco17": np.float32, "kp_feet6": np.float32,
}


def file_name(gender: str) -> str:
    return f"open_body_{gender}.npz"


def to_file_arrays(arrays: dict, metadata: dict) -> dict:
    """Cast to the shipped dtypes and add the metadata as a 0-d JSON string."""
    out = {k: np.asarray(v, dtype=DTYPES[k]) if k in DTYPES else np.asarray(v) for k, v in arrays.items()}
    out["metadata"] = np.array(json.dumps(metadata, sort_keys=True))
    return out


def write_npz(path: Path, arrays: dict, metadata: dict) -> None:
    """Atomic compressed write (``synth.atomic_io``)."""
    with atomic_open(path, "wb") as f:
        np.savez_compressed(f, **to_file_arrays(arrays, metadata))
