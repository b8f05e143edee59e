"""In-memory sources: a list of samples, and a synthetic keypoint source for smoke tests.

``synthetic_keypoint_samples`` makes random but learnable keypoint-only
samples (no body model, no files): random 3D joints, keypoints as a fixed
linear function of them, orthographic 2D through a random weak-perspective
camera.  It exists so that the trainer can be exercised before any shards are
generated (``kind: memory`` in a config, and the tests).
"""
from __future__ import annotations

from typing import Dict, List, Optional

import numpy as np

from .augment import FlipMaps, augment_sample
from .sample import make_sample

__all__ = ["MemorySource", "synthetic_keypoint_samples"]


class MemorySource:
    def __init__(self, samples: List[Dict], name: str = "memory", augment=None,
                 flip_maps: Optional[FlipMaps] = None, crop_size: float = 224.0):
        self.samples, self.name, self.augment = samples, name, augment
        self.flip_maps, self.crop_size = flip_maps, crop_size

    def __len__(self):
        return len(self.samples)

    def get(self, index: int, rng=None) -> Dict:
        s = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in self.samples[index].items()}
        if rng is not None and self.augment is not None:
            augment_sample(s, self.augment, rng, self.flip_maps, self.crop_size)
        return s


def synthetic_keypoint_samples(num_samples: int, num_keypoints: int = 17, num_joints: int = 24,
                               num_vertices: int = 0, seed: int = 0, with_image: int = 0,
                               latent_dim: int = 6) -> List[Dict]:
    """Random learnable samples: 3D joints from a ``latent_dim``-dimensional linear model.

    ``with_image`` > 0 adds (3, with_image, with_image) noise images.
    """
    rng = np.random.default_rng(seed)
    fixed = np.random.default_rng(12345)
    basis = fixed.normal(0, 0.3 / np.sqrt(latent_dim), (num_joints * 3, latent_dim))
    mix = fixed.normal(0, 1 / np.sqrt(num_joints), (num_keypoints, num_joints))
    vmix = fixed.normal(0, 1 / np.sqrt(num_joints), (num_vertices, num_joints))
    out = []
    for _ in range(num_samples):
        j = (basis @ rng.normal(0, 1, latent_dim)).reshape(num_joints, 3).astype(np.float32)
        j -= j[:1]
        k3 = (mix @ j).astype(np.float32)
        k3 -= j[:1]
        cam = np.array([rng.uniform(0.8, 1.2), rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1)], np.float32)
        k2 = cam[0] * (k3[:, :2] + cam[1:])
        vis = (rng.random(num_keypoints) > 0.05).astype(np.float32)
        inp = np.concatenate([k2 * vis[:, None], vis[:, None]], 1)
        verts = (vmix @ j).astype(np.float32) if num_vertices else None
        img = None
        if with_image:
            img = rng.normal(0, 1, (3, with_image, with_image)).astype(np.float32)
        out.append(make_sample(inp, k2, np.ones(num_keypoints, np.float32), joints_3d=j, keypoints_3d=k3,
                               vertices=verts, camera=cam, image=img))
    return out
