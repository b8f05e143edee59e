"""One chunk of samples from the body model: orientation, consistency of parameters and arrays."""
import numpy as np
import pytest
from synth_helpers import scratch, write_model  # noqa: F401

from smpl_layer.rotations import axis_angle_to_matrix, rot_x, rot_y
from synth import geometry
from synth import rng as R
from synth.bodies import load_bodies
from synth.config import GenerateConfig
from synth.recipe import project
from synth.samples import make_samples


@pytest.fixture(scope="module")
def bodies(scratch):
    path = write_model(scratch / "SMPL_NEUTRAL.npz")
    return load_bodies(path, keypoints="coco17")


def _batch(n=64, seed=0):
    rng = np.random.default_rng(seed)
    pose = rng.normal(0, 0.2, (n, 72)).astype(np.float32)
    # world root: random heading, some lean, y-up
    world = rot_y(rng.uniform(-np.pi, np.pi, n)) @ rot_x(rng.uniform(-0.3, 0.3, n))
    from smpl_layer.rotations import matrix_to_axis_angle
    pose[:, :3] = matrix_to_axis_angle(world)
    trans = rng.normal(0, 1, (n, 3)).astype(np.float32)
    betas = rng.normal(0, 1, (n, 10)).astype(np.float32)
    return pose, trans, betas, np.array(["neutral"] * n, object), R.sample_key(11, np.arange(n))


def test_sample_is_the_rotated_world_mesh(bodies):
    cfg = GenerateConfig()
    cfg.vertices = "float32"
    pose, trans, betas, genders, keys = _batch()
    out = make_samples(bodies, pose, trans, betas, genders, keys, cfg)
    m = bodies.neutral
    # the world mesh rotated about the origin by G = R_aug R0 Ry(-heading), then root-centred
    ang = out["global_rotation"].astype(np.float64)
    G = geometry.camera_rotation(ang[:, 0], ang[:, 1], ang[:, 2]) @ geometry.canonical_transform(
        axis_angle_to_matrix(pose[:, :3].astype(np.float64)))
    world = m(pose, betas, trans)
    v = np.einsum("bij,bvj->bvi", G, world.vertices)
    j = np.einsum("bij,bvj->bvi", G, world.joints)
    v -= j[:, :1]
    np.testing.assert_allclose(out["vertices"], v, atol=2e-5)
    # stored parameters reproduce the stored arrays, pelvis at the origin
    again = m(out["pose"], out["betas"], out["trans"])
    np.testing.assert_allclose(again.joints, out["joints_3d"], atol=1e-5)
    assert np.abs(out["joints_3d"][:, 0]).max() < 1e-6
    kp = m.keypoints(out["pose"], out["betas"], out["trans"], "coco17")
    np.testing.assert_allclose(kp, out["keypoints_3d"], atol=1e-5)
    np.testing.assert_allclose(project(out["keypoints_3d"], out["camera"]), out["keypoints_2d_target"], atol=1e-4)


def test_zero_rotation_is_upright_and_facing_the_camera(bodies):
    cfg = GenerateConfig()
    cfg.rotation.roll_deg = cfg.rotation.pitch_deg = cfg.rotation.yaw_deg = (0.0, 0.0)
    cfg.vertices = "none"
    pose, trans, betas, genders, keys = _batch()
    pose[:, 3:] = 0  # rest pose, only the heading varies (no lean)
    pose[:, :3] = 0
    pose[:, 1] = np.linspace(-3, 3, len(pose))
    betas[:] = betas[0]
    out = make_samples(bodies, pose, trans, betas, genders, keys, cfg)
    k = out["keypoints_3d"]
    # head above the feet in the image (y down), the body's left (L_shoulder) on the image right,
    # and the face (nose) nearer the camera than the ears
    assert (k[:, 0, 1] < k[:, 15, 1]).all()
    assert (k[:, 5, 0] > k[:, 6, 0]).all()
    assert (k[:, 0, 2] < k[:, 3, 2]).all()
    # every sample looks the same: the heading was removed
    np.testing.assert_allclose(k - k.mean(0), 0, atol=1e-4)


def test_keypoint_sets_smpl24_and_user_h36m17(scratch):
    from smpl_layer.keypoints import H36M17
    from synth.motion.procedural.skeleton import REST_JOINTS
    path = write_model(scratch / "kp_model.npz")
    b24 = load_bodies(path, keypoints="smpl24")
    cfg = GenerateConfig()
    cfg.vertices = "none"
    pose, trans, betas, genders, keys = _batch(16)
    out = make_samples(b24, pose, trans, betas, genders, keys, cfg)
    assert out["keypoints_3d"].shape == (16, 24, 3)
    np.testing.assert_allclose(out["keypoints_3d"], out["joints_3d"], atol=1e-6)
    # an H36M-style regressor supplied by the user: each row the vertices nearest a joint
    v = np.load(path)["v_template"]
    joint_of = {"pelvis": 0, "R_hip": 2, "R_knee": 5, "R_ankle": 8, "L_hip": 1, "L_knee": 4, "L_ankle": 7,
                "spine": 3, "thorax": 9, "neck": 12, "head": 15, "L_shoulder": 16, "L_elbow": 18, "L_wrist": 20,
                "R_shoulder": 17, "R_elbow": 19, "R_wrist": 21}
    reg = np.zeros((17, len(v)), np.float32)
    for k, name in enumerate(H36M17):
        near = np.argsort(np.linalg.norm(v - REST_JOINTS[joint_of[name]], axis=1))[:5]
        reg[k, near] = 0.2
    np.save(scratch / "J_regressor_h36m.npy", reg)
    bh = load_bodies(path, keypoints="h36m17", regressor=str(scratch / "J_regressor_h36m.npy"))
    out = make_samples(bh, pose, trans, betas, genders, keys, cfg)
    assert out["keypoints_3d"].shape == (16, 17, 3)
    kp = bh.neutral.keypoints(out["pose"], out["betas"], out["trans"], "h36m17")
    np.testing.assert_allclose(kp, out["keypoints_3d"], atol=1e-5)


@pytest.mark.parametrize("genders", [["male"] * 5 + ["female"] * 7, ["male", "female"] * 6, ["female"] * 12])
def test_mesh_written_into_the_callers_buffer_equals_a_fresh_one(genders):
    """Mixed-gender chunks: a model's rows in one run land in the buffer in place, others are
    copied there; either way every array has the bytes of a call without a buffer."""
    bodies = load_bodies("open", keypoints="coco17")
    cfg = GenerateConfig()
    cfg.vertices = "float16"
    pose, trans, betas, _, keys = _batch(12, seed=3)
    g = np.array(genders, object)
    fresh = make_samples(bodies, pose, trans, betas, g, keys, cfg)
    buf = np.full((12, bodies.neutral.num_vertices, 3), np.nan, np.float32)
    into = make_samples(bodies, pose, trans, betas, g, keys, cfg, buf)
    assert np.shares_memory(into["vertices"], buf)
    assert set(into) == set(fresh) and all(into[k].tobytes() == fresh[k].tobytes() for k in fresh)
    neutral = make_samples(bodies, pose, trans, betas, np.array(["neutral"] * 12, object), keys, cfg)
    assert not np.allclose(neutral["vertices"], fresh["vertices"], atol=1e-3)  # the genders' models differ
