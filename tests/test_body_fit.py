"""Pose and shape from joints and a coarse mesh (smpl_layer.body_fit), checked against the layer itself."""
import numpy as np
import pytest

from smpl_layer import BodyModel
from smpl_layer.body_fit import (
    FitConfig,
    FitPlan,
    fit_body,
    global_rotations,
    kabsch,
    local_rotations,
    posed_points_affine,
)
from smpl_layer.rotations import axis_angle_to_matrix, random_rotation
from synth.motion.motion_file import SHIPPED, read_motion_set


@pytest.fixture(scope="module")
def body():
    return BodyModel.load("open")


@pytest.fixture(scope="module")
def bodies(body):
    """30 poses of the shipped CMU motion, random betas N(0, 1), and the 216-vertex coarse level's ids."""
    from train.model.mesh_hierarchy import HierarchyConfig, compute_mesh_hierarchy

    ms = read_motion_set(SHIPPED["cmu"])
    rng = np.random.default_rng(3)
    pose = ms.pose[rng.choice(len(ms.pose), 30, replace=False)].astype(np.float32)
    betas = rng.normal(0, 1, (30, 10)).astype(np.float32)
    vid = compute_mesh_hierarchy(body.v_template, body.faces, HierarchyConfig(counts=(216, 54))).select_full[1]
    return pose, betas, body(pose, betas), vid


def test_kabsch_recovers_a_rotation():
    rng = np.random.default_rng(0)
    R = random_rotation(rng, 5)                       # (5, 3, 3)
    x = rng.normal(size=(5, 7, 3))
    y = np.einsum("bcd,bpd->bpc", R, x) + rng.normal(size=(5, 1, 3))
    got = kabsch(y, x, np.ones((1, 7)), np.broadcast_to(np.eye(3), (5, 1, 3, 3)), 0.0)[:, 0]
    np.testing.assert_allclose(got, R, atol=1e-10)


def test_local_global_round_trip(body):
    rng = np.random.default_rng(1)
    loc = axis_angle_to_matrix(rng.normal(0, 0.5, (4, 24, 3)))
    np.testing.assert_allclose(local_rotations(global_rotations(loc, body.parents), body.parents), loc, atol=1e-12)


def test_posed_points_are_affine_in_betas_as_the_layer_poses_them(body, bodies):
    pose, betas, out, vid = bodies
    plan = FitPlan(body, vid)
    c, L = posed_points_affine(plan, axis_angle_to_matrix(pose.reshape(-1, 24, 3).astype(np.float64)))
    got = c + np.einsum("bpcs,bs->bpc", L, betas.astype(np.float64))
    np.testing.assert_allclose(got[:, :24], out.joints, atol=2e-5)
    np.testing.assert_allclose(got[:, 24:], out.vertices[:, vid], atol=2e-5)


EXACT = FitConfig(iterations=4, beta_prior=1e-4, joint_weight=1.0, parent_prior=1e-4)  # data terms alone


def test_fit_recovers_the_layers_own_body(body, bodies):
    """Exact joints and coarse vertices of the layer (any translation) -> the same mesh within millimetres."""
    pose, betas, out, vid = bodies
    shift = np.array([0.3, -0.2, 2.5], np.float32)
    p, b, pelvis = fit_body(FitPlan(body, vid, EXACT), out.joints + shift, out.vertices[:, vid] + shift)
    assert p.shape == (30, 72) and b.shape == (30, 10)
    again = body(p.astype(np.float32), b.astype(np.float32))
    err = np.linalg.norm((again.vertices - again.joints[:, :1]) - (out.vertices - out.joints[:, :1]), axis=-1)
    assert err.mean() < 0.004 and err.max() < 0.03, (err.mean(), err.max())
    np.testing.assert_allclose(pelvis, out.joints[:, 0] + shift, atol=0.01)
    # the root orientation is recovered in the targets' frame
    R0 = axis_angle_to_matrix(p[:, :3])
    assert np.degrees(np.arccos(np.clip((np.einsum("bij,bij->b", R0, axis_angle_to_matrix(pose[:, :3])) - 1) / 2,
                                        -1, 1))).max() < 3


def test_default_fit_stays_near_exact_bodies(body, bodies):
    """The priors of the default fit (for a network's noisy outputs) cost a few millimetres on exact input."""
    pose, betas, out, vid = bodies
    p, b, _ = fit_body(FitPlan(body, vid), out.joints, out.vertices[:, vid])
    again = body(p.astype(np.float32), b.astype(np.float32))
    err = np.linalg.norm((again.vertices - again.joints[:, :1]) - (out.vertices - out.joints[:, :1]), axis=-1)
    assert err.mean() < 0.015, err.mean()


def test_betas_beyond_the_limit_are_clipped_with_the_best_translation(body, bodies):
    """A body of betas 6 (twice what the generator samples at most) fits to betas clipped at 3; the
    translation is the one that is best for the clipped betas (the mean weighted residual is 0)."""
    from smpl_layer.body_fit import solve_betas

    pose, _, _, vid = bodies
    wide = np.full((30, 10), 6.0, np.float32)
    out = body(pose, wide)
    plan = FitPlan(body, vid, FitConfig(beta_prior=1e-4))
    _, b, _ = fit_body(plan, out.joints, out.vertices[:, vid])
    assert np.abs(b).max() <= 3.0 + 1e-12 and (np.abs(b) > 2.9).any()
    c, L = posed_points_affine(plan, axis_angle_to_matrix(pose.reshape(-1, 24, 3).astype(np.float64)))
    target = np.concatenate([out.joints, out.vertices[:, vid]], 1).astype(np.float64)
    betas, t = solve_betas(plan, target, c, L)
    res = target - c - np.einsum("bpcs,bs->bpc", L, betas) - t[:, None]
    np.testing.assert_allclose(np.einsum("p,bpc->bc", plan.point_weights, res), 0, atol=1e-9)
    free = FitPlan(body, vid, FitConfig(beta_prior=1e-4, beta_limit=None))
    assert np.abs(fit_body(free, out.joints, out.vertices[:, vid])[1]).max() > 4
