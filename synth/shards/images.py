"""Image-shard pieces shared by the writer and readers (docs/image_shards.md): the one JPEG codec.

An image shard is a keypoint shard plus ``images`` (JPEG bytes per sample, a
variable-length uint8 dataset) and ``keypoint_visibility`` (COCO-style 0/1/2 per
target keypoint, for heatmap targets). No GL here: the images come from
``synth.render.crops.render_rgb`` and the occlusion test takes a depth map from
``synth.render.crops.render_depth``.
"""
from typing import Union

import numpy as np

VISIBILITY = "keypoint_visibility"
DEFAULT_QUALITY = 92  # as xformer generate writes them
OCCLUSION_M = 0.15  # a surface this much nearer than a keypoint hides it

# COCO visibility codes
NOT_IN_CROP, OCCLUDED, VISIBLE = 0, 1, 2


def encode_jpeg(rgb: np.ndarray, quality: int = DEFAULT_QUALITY) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> (n,) uint8 JPEG bytes (baseline, 4:2:0, libjpeg via OpenCV)."""
    import cv2
    rgb = np.asarray(rgb)
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) uint8 RGB image, got {rgb.dtype} {rgb.shape}")
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(rgb[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return buf.reshape(-1)


def decode_jpeg(buf: Union[bytes, bytearray, memoryview, np.ndarray]) -> np.ndarray:
    """JPEG bytes (uint8 array or bytes) -> (H, W, 3) uint8 RGB."""
    import cv2
    arr = np.frombuffer(buf, np.uint8) if isinstance(buf, (bytes, bytearray, memoryview)) else np.asarray(buf, np.uint8)
    img = cv2.imdecode(arr, cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError("cannot decode JPEG bytes")
    return img[..., ::-1].copy()


def keypoint_visibility(keypoints_3d: np.ndarray, target: np.ndarray, depth: np.ndarray,
                        occlusion_m: float = OCCLUSION_M) -> np.ndarray:
    """(N, K) uint8 COCO codes for the target keypoints of rendered crops.

    keypoints_3d (N, K, 3) root-relative camera frame; target (N, K, 2) their crop pixels;
    depth (N, H, W) camera-frame Z of the front surface (+inf off the body). A keypoint is
    0 outside the crop, 1 when the surface at its pixel is more than ``occlusion_m`` nearer
    the camera than the keypoint (another body part in front of it), else 2. Keypoints sit
    inside the body up to ~0.12 m under their own surface (hips, shoulders), hence the
    margin: the test is a rough one, fit for heatmap weighting, not for evaluation.
    """
    kp = np.asarray(keypoints_3d, np.float64)
    tgt = np.asarray(target, np.float64)
    depth = np.asarray(depth)
    n, h, w = depth.shape
    cols, rows = np.floor(tgt[..., 0]).astype(np.int64), np.floor(tgt[..., 1]).astype(np.int64)
    inside = (cols >= 0) & (cols < w) & (rows >= 0) & (rows < h)
    surface = np.full(cols.shape, np.inf)
    idx = np.nonzero(inside)
    surface[idx] = depth[idx[0], rows[idx], cols[idx]]
    occluded = surface < kp[..., 2] - occlusion_m
    vis = np.where(inside, np.where(occluded, OCCLUDED, VISIBLE), NOT_IN_CROP)
    return vis.astype(np.uint8)


def blank_outside(images: np.ndarray, window: np.ndarray) -> np.ndarray:
    """Black out, in place, the pixels of images (N, H, W, 3) outside windows (N, 4) x0, y0, x1, y1.

    A pixel (column c, row r) is kept when its centre (c + 0.5, r + 0.5) lies in [x0, x1) x [y0, y1),
    the test the keypoints take, so no kept keypoint falls on a blank pixel's centre side."""
    n, h, w = images.shape[:3]
    cx, cy = np.arange(w) + 0.5, np.arange(h) + 0.5
    for i in range(n):
        x0, y0, x1, y1 = window[i]
        keep = ((cy >= y0) & (cy < y1))[:, None] & ((cx >= x0) & (cx < x1))[None, :]
        if not keep.all():
            images[i][~keep] = 0
    return images
