"""Every path of the body layer against the previous (plain) implementation, kept below.

The layer was rearranged for speed (fewer calls in Rodrigues and forward kinematics,
reused scratch arrays, contiguous reductions); the arithmetic was not. Generated
datasets depend on that (the same seed must give the same bytes), so each path is
checked to 1e-6 m and to the bit, at batch sizes that hit every chunking case.
"""
import numpy as np
import pytest
from conftest import random_inputs
from model_writers import random_model, smplh_parents, write_npz

from smpl_layer import BodyModel
from smpl_layer.rotations import axis_angle_to_matrix

TOL = 1e-6  # metres

# ---- the previous implementation (smpl_layer/lbs.py and rotations.py before the speed-up) ----

BATCH_CHUNK = 64
TRANSFORM_CHUNK = 8


def prev_axis_angle_to_matrix(aa):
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


def prev_pose_to_rotmats(pose, num_joints):
    if pose.ndim == 4:
        return pose.astype(np.float64, copy=False)
    return prev_axis_angle_to_matrix(pose.reshape(pose.shape[0], num_joints, 3).astype(np.float64))


def prev_blend_coefficients(betas, pose_feat):
    B = betas.shape[0]
    parts = [np.ones((B, 1), np.float32)]
    if pose_feat is not None:
        parts.append(pose_feat.astype(np.float32))
    parts.append(betas.astype(np.float32))
    return np.ascontiguousarray(np.concatenate(parts, axis=1))


def prev_skinning_operands(v_template, shapedirs, posedirs, weights):
    cols = [v_template[:, :, None]]
    if posedirs is not None:
        cols.append(posedirs)
    cols.append(shapedirs)
    full = np.concatenate(cols, axis=2).astype(np.float32)
    M = np.ascontiguousarray(full.transpose(2, 1, 0).reshape(full.shape[2], -1))
    return M, np.ascontiguousarray(weights.T, dtype=np.float32)


def prev_forward_kinematics(rotmats, joints, parents):
    depth = np.zeros(len(parents), np.int64)
    for j in range(1, len(parents)):
        depth[j] = depth[parents[j]] + 1
    levels = [np.nonzero(depth == d)[0] for d in range(1, depth.max() + 1)]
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


def prev_skin(M, Wt, coef, A_stacked):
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


def prev_forward(model, pose, betas, trans=None, vertex_ids=None, with_vertices=True):
    """(vertices of ``vertex_ids`` or all, or None; joints), float32, as the previous layer computed them."""
    d = model.data
    J = model.num_joints
    n = betas.shape[1]
    jt = d.J_regressor @ d.v_template.astype(np.float64)
    jsd = np.einsum("jv,vcs->jcs", d.J_regressor.astype(np.float64), d.shapedirs.astype(np.float64)).reshape(3 * J, -1)
    rest = jt[None].astype(np.float64) + (betas.astype(np.float64) @ jsd[:, :n].T).reshape(-1, J, 3)
    rot = prev_pose_to_rotmats(pose, J)
    joints, A = prev_forward_kinematics(rot, rest, model.parents)
    verts = None
    if with_vertices:
        sel = slice(None) if vertex_ids is None else vertex_ids
        pd = None if d.posedirs is None else d.posedirs[sel]
        M, Wt = prev_skinning_operands(d.v_template[sel], d.shapedirs[sel], pd, d.weights[sel])
        feat = None if d.posedirs is None else (rot[:, 1:] - np.eye(3)).reshape(rot.shape[0], -1)
        B = A.shape[0]
        stacked = np.ascontiguousarray(A.transpose(0, 2, 3, 1).reshape(B * 12, J), dtype=np.float32)
        verts = prev_skin(M, Wt, prev_blend_coefficients(betas, feat), stacked)
    joints = joints.astype(np.float32)
    if trans is not None:
        t = trans.astype(np.float32)[:, None]
        joints += t
        if verts is not None:
            verts += t
    return verts, joints


# ---- the comparisons ------------------------------------------------------------------------

def _same(new, old):
    assert new.dtype == old.dtype and new.shape == old.shape
    assert np.abs(new.astype(np.float64) - old).max() <= TOL
    assert new.tobytes() == old.tobytes()  # the same bits: datasets generated before stay reproducible


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    d = tmp_path_factory.mktemp("paths")
    rng = np.random.default_rng(7)
    out = {
        "smpl": BodyModel.load(write_npz(d / "SMPL_NEUTRAL.npz", random_model(2000, 10, seed=1))),
        "no_posedirs": BodyModel.load(write_npz(d / "plain.npz", random_model(1500, 10, seed=2, posedirs=False))),
        "smplh": BodyModel.load(write_npz(d / "model.npz", random_model(1200, 16, smplh_parents(), seed=3))),
    }
    for m in out.values():
        reg = np.zeros((17, m.num_vertices), np.float32)
        for k in range(17):
            reg[k, rng.choice(m.num_vertices, 8, replace=False)] = 1 / 8
        m.add_keypoint_set("coco17", reg, [f"k{i}" for i in range(17)])
    return out


def _inputs(rng, model, B):
    pose, betas, trans = random_inputs(rng, B, model.num_joints, min(10, model.num_betas) - B % 3)
    pose[:, 3:6] = 0.0    # an identity joint rotation
    pose[:, 6:9] = 1e-5   # a tiny one (Rodrigues' series branch)
    pose[0, 9:12] = [np.pi, 0.0, 0.0]
    return pose, betas, trans


@pytest.mark.parametrize("name", ["smpl", "no_posedirs", "smplh"])
@pytest.mark.parametrize("B", [1, 2, 9, 64, 65, 130])
def test_every_path_equals_the_previous_implementation(models, name, B, rng):
    m = models[name]
    pose, betas, trans = _inputs(rng, m, B)
    v_old, j_old = prev_forward(m, pose, betas, trans)
    out = m(pose, betas, trans)
    _same(out.vertices, v_old)
    _same(out.joints, j_old)
    _same(m(pose, betas, trans, return_vertices=False).joints, j_old)  # joints only
    v_old2, _ = prev_forward(m, pose, betas)
    _same(m(pose, betas).vertices, v_old2)  # no translation
    rot = prev_axis_angle_to_matrix(pose.reshape(B, m.num_joints, 3)).astype(np.float32)
    _same(m(rot, betas, trans).vertices, prev_forward(m, rot, betas, trans)[0])  # rotation-matrix input
    # keypoint subset: only the regressor's vertices are skinned, then regressed
    reg = m.keypoint_set("coco17").regressor
    vids = np.nonzero(np.any(reg != 0, axis=0))[0]
    v_sub, _ = prev_forward(m, pose, betas, vertex_ids=vids)
    kp, joints = m.keypoints(pose, betas, trans, "coco17", return_joints=True)
    _same(kp, np.matmul(np.ascontiguousarray(reg[:, vids]), v_sub) + trans[:, None])
    _same(joints, j_old)
    _same(m.keypoints(pose, betas, trans, "smpl24"), j_old[:, m.keypoint_set("smpl24").joint_ids])


def test_rodrigues_equals_the_previous_implementation(rng):
    aa = np.concatenate([rng.normal(0, s, (4000, 3)) for s in (1e-5, 0.3, 2.0, 6.0)])
    aa[::5] *= 1e-6  # mixes the series branch into the same call
    aa = np.concatenate([aa, [[0, 0, 0], [-0.0, 0, 0], [np.pi, 0, 0], [0, 0, -np.pi]]])
    for dtype in (np.float64, np.float32):
        for shape in ((-1, 3), (2, -1, 3)):
            x = aa.astype(dtype).reshape(shape)
            new, old = axis_angle_to_matrix(x), prev_axis_angle_to_matrix(x)
            assert new.dtype == old.dtype == dtype
            assert new.tobytes() == old.tobytes()
