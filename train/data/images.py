"""Image helpers shared by the image sources: decode, crop, normalise."""
from __future__ import annotations

import numpy as np

from synth.shards.images import decode_jpeg  # one decoder for the shards' JPEG bytes

from .sample import IMAGENET_MEAN, IMAGENET_STD

__all__ = ["decode_jpeg", "read_image", "crop_square", "to_network"]


def read_image(path) -> np.ndarray:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise OSError(f"cannot read image {path}")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def crop_square(img: np.ndarray, cx: float, cy: float, side: float, out_size: int) -> np.ndarray:
    """Square crop of ``side`` pixels centred at (cx, cy) (continuous coordinates), resized.

    Pixel ``u`` of the image maps to ``(u - (cx - side/2)) * out_size / side`` in the crop;
    outside the image the crop is black.
    """
    import cv2

    s = out_size / side
    x0, y0 = cx - side / 2, cy - side / 2
    # cv2 maps pixel centres (integer coordinates): centre c + 0.5 -> (c + 0.5 - x0) * s - 0.5
    m = np.array([[s, 0, -x0 * s + 0.5 * s - 0.5], [0, s, -y0 * s + 0.5 * s - 0.5]], np.float64)
    return cv2.warpAffine(img, m, (out_size, out_size), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)


def resize(img: np.ndarray, size: int) -> np.ndarray:
    import cv2

    if img.shape[0] == size and img.shape[1] == size:
        return img
    interp = cv2.INTER_AREA if img.shape[0] > size else cv2.INTER_LINEAR
    return cv2.resize(img, (size, size), interpolation=interp)


def to_network(img: np.ndarray) -> np.ndarray:
    """HxWx3 uint8 RGB -> 3xHxW float32, ImageNet-normalised."""
    x = img.astype(np.float32) / 255.0
    x = (x - IMAGENET_MEAN) / IMAGENET_STD
    return np.ascontiguousarray(x.transpose(2, 0, 1))
