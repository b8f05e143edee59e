"""Linear blend skinning, one pure function per step (smplx ``lbs.py`` order).

Arrays are batch-minor inside the skinning kernels, ``(V, 3, B)``, so that every
heavy step is one large matrix product (BLAS stays busy) and the per-vertex
transform application runs over contiguous batch rows.
"""
import numpy as np

from .rotations import axis_angle_to_matrix

VERTEX_CHUNK = 1024  # vertices per block: keeps a block's transforms in cache


def pose_to_rotmats(pose, num_joints):
    """pose: (B, J*3) axis-angle or (B, J, 3, 3). Returns (B, J, 3, 3) float64."""
    if pose.ndim == 4:
        return pose.astype(np.float64, copy=False)
    return axis_angle_to_matrix(pose.reshape(pose.shape[0], num_joints, 3).astype(np.float64))


def pose_feature(rotmats):
    """(B, J, 3, 3) -> (B, 9*(J-1)): the pose-corrective inputs R_j - I for j >= 1."""
    B = rotmats.shape[0]
    return (rotmats[:, 1:] - np.eye(3)).reshape(B, -1)


def blend_coefficients(betas, pose_feat):
    """Stack [1, pose_feat, betas] into (B, 1+P+n) to multiply fused blend blocks."""
    B = betas.shape[0]
    parts = [np.ones((B, 1), np.float32)]
    if pose_feat is not None:
        parts.append(pose_feat.astype(np.float32))
    parts.append(betas.astype(np.float32))
    return np.ascontiguousarray(np.concatenate(parts, axis=1))


def skinning_blocks(v_template, shapedirs, posedirs, weights, chunk=VERTEX_CHUNK):
    """Precompute per-vertex-block operands of ``skin`` (they never change per call).

    v_template (V,3), shapedirs (V,3,S), posedirs (V,3,P)|None, weights (V,J).
    Returns a list of (start, end, M (1+P+S, 3n), Wt (J, n)) with M's columns
    ordered (coordinate, vertex) so that products land as (B, 3, n).
    """
    V = v_template.shape[0]
    cols = [v_template[:, :, None]]
    if posedirs is not None:
        cols.append(posedirs)
    cols.append(shapedirs)
    full = np.concatenate(cols, axis=2).astype(np.float32)  # (V, 3, K)
    blocks = []
    for s in range(0, V, chunk):
        e = min(s + chunk, V)
        M = np.ascontiguousarray(full[s:e].transpose(2, 1, 0).reshape(full.shape[2], 3 * (e - s)))
        Wt = np.ascontiguousarray(weights[s:e].T, dtype=np.float32)
        blocks.append((s, e, M, Wt))
    return blocks


def rest_joints(betas, joint_template, joint_shapedirs):
    """Shaped rest joints without building vertices (J_regressor is linear).

    betas (B, n), joint_template (J, 3), joint_shapedirs (J*3, S) -> (B, J, 3) float64.
    """
    n = betas.shape[1]
    J = joint_template.shape[0]
    return joint_template[None].astype(np.float64) + (betas.astype(np.float64) @ joint_shapedirs[:, :n].T).reshape(-1, J, 3)


def kinematic_levels(parents):
    """Group joints by depth so forward kinematics runs one batched product per level."""
    depth = np.zeros(len(parents), np.int64)
    for j in range(1, len(parents)):
        depth[j] = depth[parents[j]] + 1
    return [np.nonzero(depth == d)[0] for d in range(1, depth.max() + 1)]


def forward_kinematics(rotmats, joints, parents, levels):
    """Rigid transforms of the kinematic chain.

    rotmats (B, J, 3, 3), joints (B, J, 3) rest joints, parents (J,).
    Returns posed joints (B, J, 3) and skinning transforms (B, J, 3, 4) that map
    rest-pose points to posed points (rest joint location removed), float64.
    """
    rel = joints.copy()
    rel[:, 1:] -= joints[:, parents[1:]]
    R = np.empty_like(rotmats)
    t = np.empty_like(joints)
    R[:, 0] = rotmats[:, 0]
    t[:, 0] = rel[:, 0]
    for idx in levels:
        par = parents[idx]
        Rp = R[:, par]
        R[:, idx] = Rp @ rotmats[:, idx]
        t[:, idx] = (Rp @ rel[:, idx, :, None])[..., 0] + t[:, par]
    A = np.empty(rotmats.shape[:2] + (3, 4))
    A[..., :3] = R
    A[..., 3] = t - (R @ joints[..., None])[..., 0]
    return t, A


def stacked_transforms(A):
    """(B, J, 3, 4) -> (B*12, J) float32, so one product with Wt skins a whole batch."""
    B, J = A.shape[:2]
    return np.ascontiguousarray(A.transpose(0, 2, 3, 1).reshape(B * 12, J), dtype=np.float32)


def skin(blocks, coef, A_stacked, num_vertices):
    """Blend shapes + pose correctives + LBS, vertex block by vertex block.

    blocks from ``skinning_blocks``; coef (B, K') (K' <= K: leading columns used);
    A_stacked (B*12, J). Returns posed vertices (B, V, 3) float32, no translation.
    """
    B, K = coef.shape
    out = np.empty((B, num_vertices, 3), np.float32)
    out_t = out.transpose(0, 2, 1)  # (B, 3, V) view
    for s, e, M, Wt in blocks:
        n = e - s
        vp = (coef @ M[:K]).reshape(B, 1, 3, n)
        T = (A_stacked @ Wt).reshape(B, 3, 4, n)
        T[:, :, :3] *= vp  # in place: T's rotation columns times the rest-pose coordinates
        np.sum(T, axis=2, out=out_t[:, :, s:e])
    return out
