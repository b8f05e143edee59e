"""Linear blend skinning, one pure function per step (smplx ``lbs.py`` order).

Inside ``skin`` arrays are vertex-minor, ``(B, 3, V)``: the blend shapes and the
skinning transforms of a whole sub-batch are each one large matrix product (BLAS
stays busy, as opposed to B small products), and applying the transforms runs
over long contiguous vertex rows.
"""
import numpy as np

from .rotations import axis_angle_to_matrix

BATCH_CHUNK = 64  # bodies per blend-shape product
TRANSFORM_CHUNK = 8  # bodies per transform pass (measured best for 7k-13k vertex models)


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
    """Stack [1, pose_feat, betas] into (B, 1+P+n) to multiply the fused blend matrix."""
    B = betas.shape[0]
    parts = [np.ones((B, 1), np.float32)]
    if pose_feat is not None:
        parts.append(pose_feat.astype(np.float32))
    parts.append(betas.astype(np.float32))
    return np.ascontiguousarray(np.concatenate(parts, axis=1))


def skinning_operands(v_template, shapedirs, posedirs, weights):
    """Precompute the two fixed operands of ``skin`` (they never change per call).

    v_template (V,3), shapedirs (V,3,S), posedirs (V,3,P)|None, weights (V,J).
    Returns M (1+P+S, 3V) with columns ordered (coordinate, vertex), so that
    coef @ M lands as (B, 3, V), and Wt (J, V).
    """
    cols = [v_template[:, :, None]]
    if posedirs is not None:
        cols.append(posedirs)
    cols.append(shapedirs)
    full = np.concatenate(cols, axis=2).astype(np.float32)  # (V, 3, K)
    M = np.ascontiguousarray(full.transpose(2, 1, 0).reshape(full.shape[2], -1))
    return M, np.ascontiguousarray(weights.T, dtype=np.float32)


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


def skin(M, Wt, coef, A_stacked, batch_chunk=BATCH_CHUNK, transform_chunk=TRANSFORM_CHUNK):
    """Blend shapes + pose correctives + LBS for a batch.

    M (K, 3V), Wt (J, V) from ``skinning_operands``; coef (B, K') uses M's
    leading K' rows; A_stacked (B*12, J). Returns (B, V, 3) float32, no translation.
    The blend product runs per ``batch_chunk`` bodies, so M (18 MB for SMPL) is read
    once per chunk; the per-vertex transforms (12 x V floats per body) are built and
    applied ``transform_chunk`` bodies at a time so they stay in cache: applying
    them is memory-bound, not compute-bound.
    """
    B, K = coef.shape
    V = Wt.shape[1]
    out = np.empty((B, V, 3), np.float32)
    for s in range(0, B, batch_chunk):
        e = min(s + batch_chunk, B)
        vp = (coef[s:e] @ M[:K]).reshape(e - s, 1, 3, V)
        for s2 in range(s, e, transform_chunk):
            e2 = min(s2 + transform_chunk, e)
            T = (A_stacked[12 * s2:12 * e2] @ Wt).reshape(e2 - s2, 3, 4, V)
            T[:, :, :3] *= vp[s2 - s:e2 - s]  # in place: rotation columns times rest coordinates
            np.sum(T, axis=2, out=out[s2:e2].transpose(0, 2, 1))
    return out
