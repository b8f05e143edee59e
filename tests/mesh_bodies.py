"""Closed test meshes in the camera frame: stick-figure bodies made of capsules, boxes.

The capsule body follows SMPL's 24-joint tree; every joint lies on a bone axis, inside
the mesh, so its projection must fall inside the silhouette at least the capsules'
inscribed radius (``radius * cos(pi / sections)``) from its edge, minus sampling error,
wherever the mesh is drawn correctly.
"""
import numpy as np
import trimesh

SMPL_PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21]

# Rough SMPL rest joints, metres, y up, facing +z, left at +x, pelvis at the origin.
REST_JOINTS = np.array([
    [0.00, 0.00, 0.00], [0.06, -0.09, 0.00], [-0.06, -0.09, 0.00], [0.00, 0.11, -0.02],
    [0.10, -0.47, 0.00], [-0.10, -0.47, 0.00], [0.00, 0.25, 0.00], [0.09, -0.87, -0.04],
    [-0.09, -0.87, -0.04], [0.00, 0.31, 0.02], [0.11, -0.93, 0.08], [-0.11, -0.93, 0.08],
    [0.00, 0.52, -0.01], [0.08, 0.43, 0.00], [-0.08, 0.43, 0.00], [0.00, 0.62, 0.04],
    [0.18, 0.45, -0.01], [-0.18, 0.45, -0.01], [0.44, 0.45, -0.03], [-0.44, 0.45, -0.03],
    [0.70, 0.45, -0.03], [-0.70, 0.45, -0.03], [0.78, 0.44, -0.03], [-0.78, 0.44, -0.03],
])

TO_CAMERA = np.diag([1.0, -1.0, -1.0])  # y-up, +z-facing body -> upright, facing the camera


def rotation(rng, max_angle=np.pi):
    """A random rotation matrix (axis uniform, angle up to ``max_angle``)."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return trimesh.transformations.rotation_matrix(rng.uniform(-max_angle, max_angle), axis)[:3, :3]


def capsule_body(joints, parents=SMPL_PARENTS, radius=0.04, sections=10):
    """Union of capsules along the bones -> (vertices (V, 3) float32, faces (F, 3) int64)."""
    parts = []
    for j, p in enumerate(parents):
        if p < 0:
            continue
        a, b = np.asarray(joints[p], float), np.asarray(joints[j], float)
        length = np.linalg.norm(b - a)
        if length < 1e-6:
            continue
        cap = trimesh.creation.capsule(height=length, radius=radius, count=[sections, sections])
        # trimesh's capsule is centred on the origin along z (caps reach +-(height/2 + radius)).
        T = trimesh.geometry.align_vectors([0, 0, 1], (b - a) / length)
        T[:3, 3] = 0.5 * (a + b)
        cap.apply_transform(T)
        parts.append(cap)
    mesh = trimesh.util.concatenate(parts)
    return np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.int64)


def posed_body(rng, radius=0.04, max_angle=0.6):
    """A capsule body upright-ish in the camera frame: (vertices, faces, joints (24, 3))."""
    joints = REST_JOINTS @ (TO_CAMERA @ rotation(rng, max_angle)).T
    v, f = capsule_body(joints, radius=radius)
    return v, f, joints.astype(np.float32)


def fit_camera(points, size, margin=0.1):
    """(s, tx, ty) that centres ``points`` (N, 3) in a (H, W) crop with a margin."""
    h, w = size
    lo, hi = points[:, :2].min(0), points[:, :2].max(0)
    s = (1 - 2 * margin) * min(w / (hi[0] - lo[0]), h / (hi[1] - lo[1]))
    centre = 0.5 * (lo + hi)
    return np.array([s, w / (2 * s) - centre[0], h / (2 * s) - centre[1]], np.float32)
