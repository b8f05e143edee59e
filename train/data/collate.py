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

from .sample import FLAG_KEYS

__all__ = ["collate", "move_to"]


def collate(samples: List[Dict]) -> Dict:
    keys: List[str] = []
    for s in samples:
        for k in s:
            if k not in keys:
                keys.append(k)
    batch: Dict = {}
    for k in keys:
        present = [s[k] for s in samples if k in s]
        first = present[0]
        if isinstance(first, str):
            batch[k] = [str(s.get(k, "")) for s in samples]
            continue
        ref = np.asarray(first)
        rows = []
        for s in samples:
            if k in s:
                a = np.asarray(s[k])
                if a.shape != ref.shape:
                    raise ValueError(
                        f"collate: {k!r} has shape {a.shape} in one sample and {ref.shape} in another "
                        "(sources must share the keypoint set, joint count and body model)"
                    )
                rows.append(a)
            else:
                rows.append(np.zeros_like(ref))
        batch[k] = torch.from_numpy(np.stack(rows))
    for k in FLAG_KEYS:
        if k not in batch:
            batch[k] = torch.zeros(len(samples))
    return batch


def move_to(batch: Dict, device, non_blocking: bool = False) -> Dict:
    return {
        k: (v.to(device, non_blocking=non_blocking) if isinstance(v, torch.Tensor) else v)
        for k, v in batch.items()
    }
