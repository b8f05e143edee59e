"""A plain reference implementation of the body layer, independent of smpl_layer/lbs.py and
rotations.py: tests/test_smpl_layer_paths.py checks every path of the layer against it, to the
bit (generated datasets depend on those bits), and benchmarks/bench_smpl.py times the layer
against it.

It is the straightforward arithmetic the layer's speed-ups (fewer calls in Rodrigues and forward
kinematics, reused scratch arrays, contiguous reductions) must reproduce, written once per step
with nothing fused or reused. ``ReferenceLayer(model)`` poses a loaded ``BodyModel``'s arrays this
way, with its own per-model precomputation.
"""
import numpy as np

BATCH_CHUNK = 64
TRANSFORM_CHUNK = 8


def axis_angle_to_matrix(aa):
    aa = np.asarray(aa)
    dtype = aa.dtype if aa.dtype in (np.float32, np.float64) else np.float64
    aa = aa.astype(dtype, copy=False)
    theta2 = np.sum(aa * aa, axis=-1, keepdims=True)
    theta = np.sqrt(theta2)
    small = theta2 < 1e-8
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    x, y, z = aa[..., 0], aa[..., 1], aa[..., 2]
    zero = np.zeros_like(x)
    K = np.stack([zero, -z, y, z, zero, -x, -y, x, zero], axis=-1).reshape(aa.shape[:-1] + (3, 3))
    eye = np.eye(3, dtype=dtype)
    return (eye + a[..., None] * K + b[..., None] * (K @ K)).astype(dtype, copy=False)


def pose_to_rotmats(pose, num_joints):
    if pose.ndim == 4:
        return pose.astype(np.float64, copy=False)
    return axis_angle_to_matrix(pose.reshape(pose.shape[0], num_joints, 3).astype(np.float64))


def pose_feature(rotmats):
    B = rotmats.shape[0]
    return (rotmats[:, 1:] - np.eye(3)).reshape(B, -1)


def blend_coefficients(betas, pose_feat):
    B = betas.shape[0]
    parts = [np.ones((B, 1), np.float32)]
    if pose_feat is not None:
        parts.append(pose_feat.astype(np.float32))
    parts.append(betas.astype(np.float32))
    return np.ascontiguousarray(np.concatenate(parts, axis=1))


def skinning_operands(v_template, shapedirs, posedirs, weights):
    cols = [v_template[:, :, None]]
    if posedirs is not None:
        cols.append(posedirs)
    cols.append(shapedirs)
    full = np.concatenate(cols, axis=2).astype(np.float32)
    M = np.ascontiguousarray(full.transpose(2, 1, 0).reshape(full.shape[2], -1))
    return M, np.ascontiguousarray(weights.T, dtype=np.float32)


def rest_joints(betas, joint_template, joint_shapedirs):
    n = betas.shape[1]
    J = joint_template.shape[0]
    shaped = (betas.astype(np.float64) @ joint_shapedirs[:, :n].T).reshape(-1, J, 3)
    return joint_template[None].astype(np.float64) + shaped


def kinematic_levels(parents):
    depth = np.zeros(len(parents), np.int64)
    for j in range(1, len(parents)):
        depth[j] = depth[parents[j]] + 1
    return [np.nonzero(depth == d)[0] for d in range(1, depth.max() + 1)]


def forward_kinematics(rotmats, joints, parents, levels):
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
    B, J = A.shape[:2]
    return np.ascontiguousarray(A.transpose(0, 2, 3, 1).reshape(B * 12, J), dtype=np.float32)


def skin(M, Wt, coef, A_stacked):
    B, K = coef.shape
    V = Wt.shape[1]
    out = np.empty((B, V, 3), np.float32)
    for s in range(0, B, BATCH_CHUNK):
        e = min(s + BATCH_CHUNK, B)
        vp = (coef[s:e] @ M[:K]).reshape(e - s, 1, 3, V)
        for s2 in range(s, e, TRANSFORM_CHUNK):
            e2 = min(s2 + TRANSFORM_CHUNK, e)
            T = (A_stacked[12 * s2:12 * e2] @ Wt).reshape(e2 - s2, 3, 4, V)
            T[:, :, :3] *= vp[s2 - s:e2 - s]
            np.sum(T, axis=2, out=out[s2:e2].transpose(0, 2, 1))
    return out


class ReferenceLayer:
    """The plain forward, joints-only and keypoint paths over a BodyModel's arrays."""

    def __init__(self, model):
        d = model.data
        self.model = model
        self.has_posedirs = d.posedirs is not None
        self.joint_template = d.J_regressor @ d.v_template.astype(np.float64)
        self.joint_shapedirs = np.einsum("jv,vcs->jcs", d.J_regressor.astype(np.float64),
                                         d.shapedirs.astype(np.float64)).reshape(3 * model.num_joints, -1)
        self.levels = kinematic_levels(model.parents)
        self.full = skinning_operands(d.v_template, d.shapedirs, d.posedirs, d.weights)
        self.subsets = {}

    def _subset(self, name):
        if name not in self.subsets:
            d = self.model.data
            reg = self.model.keypoint_set(name).regressor
            vids = np.nonzero(np.any(reg != 0, axis=0))[0]
            pd = None if d.posedirs is None else d.posedirs[vids]
            self.subsets[name] = (skinning_operands(d.v_template[vids], d.shapedirs[vids], pd, d.weights[vids]),
                                  np.ascontiguousarray(reg[:, vids]))
        return self.subsets[name]

    def _chain(self, pose, betas):
        rot = pose_to_rotmats(pose, self.model.num_joints)
        joints, A = forward_kinematics(rot, rest_joints(betas, self.joint_template, self.joint_shapedirs),
                                       self.model.parents, self.levels)
        return rot, joints, A

    def _skin(self, ops, rot, betas, A):
        coef = blend_coefficients(betas, pose_feature(rot) if self.has_posedirs else None)
        return skin(ops[0], ops[1], coef, stacked_transforms(A))

    def __call__(self, pose, betas, trans=None, return_vertices=True):
        """(vertices (B, V, 3) or None, joints (B, J, 3)), float32."""
        rot, joints, A = self._chain(pose, betas)
        verts = self._skin(self.full, rot, betas, A) if return_vertices else None
        joints = joints.astype(np.float32)
        if trans is not None:
            t = trans.astype(np.float32)[:, None]
            joints += t
            if verts is not None:
                verts += t
        return verts, joints

    def keypoints(self, pose, betas, trans=None, keypoint_set="coco17"):
        """(keypoints (B, K, 3), joints (B, J, 3)), float32."""
        kset = self.model.keypoint_set(keypoint_set)
        rot, joints, A = self._chain(pose, betas)
        joints = joints.astype(np.float32)
        if kset.regressor is None:
            kp = joints[:, kset.joint_ids]
        else:
            ops, reg = self._subset(keypoint_set)
            kp = np.matmul(reg, self._skin(ops, rot, betas, A))
        if trans is not None:
            t = trans.astype(np.float32)[:, None]
            kp += t
            joints += t
        return kp, joints
