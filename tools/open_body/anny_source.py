"""Everything that touches anny and torch: models, T-pose, shape-prior draws.

Only data shipped in anny's wheel is read; its non-commercial SMPL
correspondence downloads are never used (nothing here calls anny.paths'
download helpers).
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tools.open_body.geometry import rotation_between

RIG = "makehuman"
BODY_TOPOLOGY = "anny-noeyes-notongue"  # the shipped mesh (watertight)
EYES_TOPOLOGY = "anny-notongue"  # same body plus eyeballs, only to place the COCO eye points
TPOSE_FILE = "data/mpfb2/poses/default_fk/t-pose.json"
KEYPOINTS_FILE = "data/keypoints/coco.pth"
PHENOTYPES = "default"  # gender, age, muscle, weight, height, proportions; race mix, cup size, firmness at 0.5


def anny_root() -> Path:
    import anny

    return Path(anny.__file__).resolve().parent


def anny_version() -> str:
    import anny

    return anny.__version__


def load_model(topology: str):
    """An anny model in the configuration the recipe uses (float64, dense LBS)."""
    import anny

    return anny.Anny(
        rig=RIG,
        topology=topology,
        phenotypes=PHENOTYPES,
        pose_parameterization="local-bone",
        skinning_method="lbs",
    )


def load_models():
    """(body model, body-with-eyes model); they share the rig and phenotypes."""
    body, eyes = load_model(BODY_TOPOLOGY), load_model(EYES_TOPOLOGY)
    assert body.bone_labels == eyes.bone_labels
    return body, eyes


def body_vertex_subset(body, eyes) -> np.ndarray:
    """Indices into the eyes model's vertices of the body model's vertices."""
    eyes_base = eyes.base_mesh_vertex_indices.cpu().numpy()
    body_base = body.base_mesh_vertex_indices.cpu().numpy()
    lookup = {int(b): i for i, b in enumerate(eyes_base)}
    return np.array([lookup[int(b)] for b in body_base], dtype=np.int64)


def load_tpose_rotations() -> dict[str, np.ndarray]:
    """Bone -> (3, 3) local rotation of MPFB's T-pose (Blender XYZ Euler angles)."""
    from scipy.spatial.transform import Rotation

    with open(anny_root() / TPOSE_FILE) as f:
        data = json.load(f)
    # Blender's "XYZ" Euler mode is the extrinsic x-then-y-then-z rotation.
    return {k: Rotation.from_euler("xyz", v).as_matrix() for k, v in data["bone_rotations"].items()}


def tpose_deltas(model, rotations: dict[str, np.ndarray]):
    """(1, num_bones, 4, 4) local-bone delta transforms of the T-pose."""
    import torch

    D = torch.eye(4, dtype=model.dtype).repeat(1, len(model.bone_labels), 1, 1)
    for label, R in rotations.items():
        D[0, model.bone_labels.index(label), :3, :3] = torch.as_tensor(R, dtype=model.dtype)
    return D


@dataclass(frozen=True)
class PriorConfig:
    """Which part of anny's shape prior (SimpleShapeDistribution) is drawn."""

    age_min: float = 18.0  # morphological age, years
    age_max: float = 80.0
    gender_min: float = 0.0  # anny gender: 0 male, 1 female
    gender_max: float = 1.0


GENDER_RANGES = {"neutral": (0.0, 1.0), "male": (0.0, 0.5), "female": (0.5, 1.0)}


def sample_phenotypes(model, n: int, seed: int, prior: PriorConfig) -> dict:
    """n phenotype draws from anny's shape prior restricted to ``prior`` (seeded)."""
    import torch
    from anny.shape_distribution import SimpleShapeDistribution

    def uniform(low, high):
        return torch.distributions.Uniform(torch.tensor(low, dtype=model.dtype), torch.tensor(high, dtype=model.dtype))

    dist = SimpleShapeDistribution(
        model,
        morphological_age_distribution=uniform(prior.age_min, prior.age_max),
        gender_distribution=uniform(prior.gender_min, prior.gender_max),
    )
    state = torch.random.get_rng_state()
    torch.manual_seed(seed)
    try:
        _, phen = dist.sample(n)
    finally:
        torch.random.set_rng_state(state)
    return phen


def _aim_bone(model, D, poses, bone: str, tip_bone: str, target: np.ndarray):
    """Deltas with ``bone`` rotated about its head so head->tip_bone head is ``target``.

    With W_c = B_c D_c (B_c = W_c D_c^T, fixed by the parents), rotating the
    posed bone by C in world axes means D_c' = B_c^T C B_c D_c.
    """
    import torch

    L = model.bone_labels
    b, t = L.index(bone), L.index(tip_bone)
    W = poses[:, b, :3, :3].cpu().numpy()
    Dn = D[:, b, :3, :3].cpu().numpy()
    d = (poses[:, t, :3, 3] - poses[:, b, :3, 3]).cpu().numpy()
    C = rotation_between(d, np.broadcast_to(target, d.shape))
    Bc = W @ np.swapaxes(Dn, -1, -2)
    new = np.swapaxes(Bc, -1, -2) @ C @ Bc @ Dn
    D = D.clone()
    D[:, b, :3, :3] = torch.as_tensor(new, dtype=D.dtype)
    return D


ARM_SEGMENTS = (  # (bone, tip bone, target direction in anny = SMPL x)
    ("upperarm01.L", "lowerarm01.L", (1.0, 0.0, 0.0)),
    ("upperarm01.R", "lowerarm01.R", (-1.0, 0.0, 0.0)),
    ("lowerarm01.L", "wrist.L", (1.0, 0.0, 0.0)),
    ("lowerarm01.R", "wrist.R", (-1.0, 0.0, 0.0)),
)


def tposed_batch(model, phenotypes: dict, D0, correct_arms: bool = True):
    """T-posed rest meshes and bone heads for a batch of phenotypes (anny frame).

    Returns (vertices (B, V, 3), bone_heads (B, nb, 3), deltas (B, nb, 4, 4)) as numpy.
    """
    import torch

    with torch.no_grad():
        B = len(next(iter(phenotypes.values())))
        D = D0.expand(B, -1, -1, -1).clone()
        out = model(pose_parameters=D, phenotype_kwargs=phenotypes)
        rest, poses = out["rest_bone_poses"], out["bone_poses"]
        if correct_arms:
            for start in (0, 2):  # upper arms first, then forearms (they move with them)
                for bone, tip, target in ARM_SEGMENTS[start : start + 2]:
                    D = _aim_bone(model, D, poses, bone, tip, np.asarray(target))
                transforms, poses = model.get_bone_transforms(D, rest)
        else:
            transforms, poses = model.get_bone_transforms(D, rest)
        verts = model.get_skinned_vertices(out["rest_vertices"].expand(B, -1, -1), transforms)
    return verts.cpu().numpy(), poses[:, :, :3, 3].cpu().numpy(), D.cpu().numpy()


def dense_bone_weights(model) -> np.ndarray:
    """(V, num_bones) skinning weights of the model."""
    return model.dense_vertex_bone_weights.cpu().numpy()


def keypoint_weights(model) -> tuple[list[str], np.ndarray]:
    """anny's COCO-17 + 6 foot vertex weightings on ``model``'s vertices: (names, (K, V))."""
    import torch

    data = torch.load(anny_root() / KEYPOINTS_FILE, weights_only=True, map_location="cpu")
    idx = model.base_mesh_vertex_indices.cpu()
    names = list(data.keys())
    W = np.stack([data[k][idx].double().numpy() for k in names])
    return names, W
