"""Moving the keypoint branch between the keypoint-only and the full model.

The keypoint-only model is the full module tree without the image side, so
its state dict is exactly the full model's minus the keys that pass through
an image-only module.  A keypoint branch pre-trained on MoCap therefore
initialises the full model, and a full model yields a keypoint-only model.
"""
from __future__ import annotations

from typing import Dict, List, Mapping

import torch
from torch import nn

__all__ = [
    "IMAGE_ONLY_MODULES",
    "check_shapes",
    "is_image_key",
    "keypoint_state_dict",
    "load_keypoint_state_dict",
]

#: module names whose parameters exist only when the model has an image branch
IMAGE_ONLY_MODULES = frozenset(
    {"backbone", "keypoint_decoder", "image_branch", "img_head", "image_side", "img_front", "img_back"}
)


def is_image_key(key: str) -> bool:
    return any(part in IMAGE_ONLY_MODULES for part in key.split("."))


def keypoint_state_dict(model_or_state: "nn.Module | Mapping[str, torch.Tensor]") -> Dict[str, torch.Tensor]:
    """The keypoint-side entries of a (full or keypoint-only) model's state dict."""
    sd = model_or_state.state_dict() if isinstance(model_or_state, nn.Module) else model_or_state
    return {k: v for k, v in sd.items() if not is_image_key(k)}


def check_shapes(own: Mapping[str, torch.Tensor], src: Mapping[str, torch.Tensor]) -> None:
    """ValueError naming the first keys of ``own`` whose tensor in ``src`` has another shape."""
    bad = [k for k in own if tuple(own[k].shape) != tuple(src[k].shape)]
    if bad:
        raise ValueError(f"shape mismatch for {bad[:5]}")


def load_keypoint_state_dict(model: nn.Module, state: Mapping[str, torch.Tensor]) -> List[str]:
    """Load keypoint-side weights into ``model`` (full or keypoint-only).

    Every keypoint-side parameter of ``model`` must be present in ``state`` with
    the same shape (image-side entries of ``state`` are ignored); the image side
    of a full ``model`` is left as it is.  Returns the keys that were loaded.
    """
    own = keypoint_state_dict(model)
    src = keypoint_state_dict(state)
    missing = sorted(set(own) - set(src))
    unexpected = sorted(set(src) - set(own))
    if missing or unexpected:
        raise KeyError(f"keypoint state mismatch: missing {missing[:5]}, unexpected {unexpected[:5]}")
    check_shapes(own, src)
    res = model.load_state_dict(dict(src), strict=False)
    left = [k for k in res.missing_keys if not is_image_key(k)]
    if left or res.unexpected_keys:  # pragma: no cover - guarded above
        raise RuntimeError(f"incomplete load: {left} {res.unexpected_keys}")
    return sorted(src)
