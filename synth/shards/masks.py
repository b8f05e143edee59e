"""Bit-packed binary masks: the on-disk form of silhouettes (writer and reader share these).

A mask batch (N, H, W) bool is stored as (N, H, ceil(W / 8)) uint8, packed with
``np.packbits`` along the width (big bit order: column 0 is the most significant bit
of byte 0). Unpacking needs the original width, which the shard stores as an attribute
(the crop size) and which ``unpack_masks`` takes explicitly.
"""
from typing import Union

import numpy as np


def packed_width(width: Union[int, np.integer]) -> int:
    """Bytes per packed row for a mask ``width`` pixels wide."""
    return (int(width) + 7) // 8


def pack_masks(masks: np.ndarray) -> np.ndarray:
    """(..., H, W) bool (or 0/1) -> (..., H, ceil(W/8)) uint8."""
    masks = np.asarray(masks)
    if masks.ndim < 2:
        raise ValueError(f"masks must be at least 2-D (..., H, W), got shape {masks.shape}")
    return np.packbits(masks.astype(bool, copy=False), axis=-1)


def unpack_masks(packed: np.ndarray, width: Union[int, np.integer]) -> np.ndarray:
    """(..., H, ceil(W/8)) uint8 -> (..., H, W) bool; ``width`` is the mask width in pixels."""
    packed = np.asarray(packed)
    if packed.dtype != np.uint8:
        raise ValueError(f"packed masks must be uint8, got {packed.dtype}")
    width = int(width)
    if packed.shape[-1] != packed_width(width):
        raise ValueError(
            f"packed masks have {packed.shape[-1]} bytes per row, a width of {width} needs "
            f"{packed_width(width)}")
    return np.unpackbits(packed, axis=-1, count=width).astype(bool)
