"""Root-centred, scale-normalised 2D keypoints (the lifting networks' input).

Both lifting networks (the XFormer keypoint branch and the MLP lifter) see the
2D keypoints relative to their confidence-weighted centre and divided by their
RMS radius, so the input no longer carries where the person sits in the crop
or how large it is (the paper's shift/scale jitter then changes only the camera).
The weak-perspective camera is predicted in that normalised frame and mapped
back exactly (:func:`camera_from_normalized`).
"""
from __future__ import annotations

from typing import Tuple

import torch

__all__ = ["normalize_keypoints", "camera_from_normalized"]

_EPS = 1e-6


def normalize_keypoints(xy: torch.Tensor, conf: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(B, K, 2) keypoints, (B, K) confidence -> normalised (B, K, 2), centre (B, 2), scale (B,).

    ``x' = (x - c) / r`` with ``c`` the confidence-weighted mean and ``r`` the
    weighted RMS distance to it; missing keypoints (confidence 0) stay at 0.
    A row with no keypoint at all gets c = 0, r = 1.
    """
    w = conf.clamp_min(0.0)
    wsum = w.sum(dim=1, keepdim=True)                                       # (B, 1)
    wn = (w / wsum.clamp_min(_EPS))[:, None]                                # (B, 1, K)
    # the weighted sums over the keypoints as batched products: at batch 1 this step is bound by
    # its number of operator calls, 21 written this way against 31 as sums of products
    c = torch.bmm(wn, xy)                                                   # (B, 1, 2)
    d = xy - c
    r = torch.bmm(wn, d * d).sum(dim=-1).sqrt()                             # (B, 1)
    r = torch.where(wsum > 0, r.clamp_min(1e-3), 1.0)
    out = d * ((w > 0).to(xy.dtype) / r)[..., None]
    c, r = c[:, 0], r[:, 0]
    return out, c, r


def camera_from_normalized(cam_n: torch.Tensor, centre: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """Camera (s', t') of ``x' = s' (X + t')`` in the normalised frame -> (s, t) of ``x = s (X + t)``.

    With ``x = r x' + c``: ``s = r s'`` and ``t = t' + c / s`` (exact). Shapes (B, 3), (B, 2), (B,).
    """
    s = cam_n[:, :1] * scale[:, None]
    return torch.cat([s, cam_n[:, 1:] + centre / s], dim=1)
