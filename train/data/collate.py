"""Collate samples from different sources into one batch.

Samples of a mixed batch carry different keys (a MoCap sample has no image, a
COCO sample no 3D).  The batch holds the union of the keys: a sample that
lacks an array gets zeros of the shape the others have, and its ``has_*``
flag (already 0) masks it out of the loss.  Strings become lists.
"""
from __future__ import annotations

from typing import Dict, List

import numpy as np
import torch

from .mixing import SampleBatch
from .sample import FLAG_KEYS

__all__ = ["collate", "move_to"]


def _rows(item) -> int:
    return len(item["keypoints_2d"]) if isinstance(item, SampleBatch) else 1


def collate(samples: List[Dict]) -> Dict:
    """Samples (dicts) and/or :class:`~train.data.mixing.SampleBatch` blocks -> one batch of tensors."""
    keys: List[str] = []
    for s in samples:
        for k in s:
            if k not in keys:
                keys.append(k)
    total = sum(_rows(s) for s in samples)
    batch: Dict = {}
    for k in keys:
        holder = next(s for s in samples if k in s)
        first = holder[k][0] if isinstance(holder, SampleBatch) else holder[k]
        if isinstance(first, str):
            names: List[str] = []
            for s in samples:
                if isinstance(s, SampleBatch):
                    names += [str(x) for x in s[k]] if k in s else [""] * _rows(s)
                else:
                    names.append(str(s.get(k, "")))
            batch[k] = names
            continue
        ref = np.asarray(first)
        rows = []
        for s in samples:
            n = _rows(s)
            if isinstance(s, SampleBatch):
                a = np.asarray(s[k]) if k in s else np.zeros((n,) + ref.shape, ref.dtype)
            else:
                a = (np.asarray(s[k]) if k in s else np.zeros_like(ref))[None]
            if a.shape[1:] != ref.shape:
                raise ValueError(
                    f"collate: {k!r} has shape {a.shape[1:]} in one sample and {ref.shape} in another "
                    "(sources must share the keypoint set, joint count and body model)"
                )
            rows.append(a)
        batch[k] = torch.from_numpy(np.concatenate(rows) if len(rows) > 1 else np.ascontiguousarray(rows[0]))
    for k in FLAG_KEYS:
        if k not in batch:
            batch[k] = torch.zeros(total)
    return batch


def move_to(batch: Dict, device, non_blocking: bool = False) -> Dict:
    return {
        k: (v.to(device, non_blocking=non_blocking) if isinstance(v, torch.Tensor) else v)
        for k, v in batch.items()
    }
