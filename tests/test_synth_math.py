"""Pure math of the sample recipe: RNG, rotations, camera fit, jitter, noise, subsampling, config."""
import numpy as np
import pytest
from synth_helpers import expected_count

from smpl_layer.rotations import (
    axis_angle_to_matrix,
    euler_xyz,
    euler_xyz_quat,
    quat_to_axis_angle,
    rot_x,
    rot_y,
    rot_z,
)
from synth import geometry, recipe
from synth import rng as R
from synth.config import ConfigError, GenerateConfig, load_yaml
from synth.motion.source import subsample_count, subsample_frames


def test_counter_rng_is_a_function_of_key_and_slot():
    keys = R.sample_key(7, np.arange(1000))
    assert len(np.unique(keys)) == 1000 and (keys >= 0).all()
    u = R.uniform(keys, 0, 4)
    # the same sample's numbers whatever else is in the batch
    np.testing.assert_array_equal(R.uniform(keys[500:501], 0, 4), u[500:501])
    assert not np.array_equal(R.sample_key(8, np.arange(10)), keys[:10])
    assert 0 <= u.min() and u.max() < 1 and abs(u.mean() - 0.5) < 0.02
    z = R.normal(keys, 64, 3).ravel()
    assert abs(z.mean()) < 0.06 and abs(z.std() - 1) < 0.05


def test_camera_rotation_axes():
    # roll about the optical axis keeps z; pitch keeps x; yaw keeps y (camera frame)
    a = 0.3
    assert np.allclose(geometry.camera_rotation(a, 0, 0) @ [0, 0, 1], [0, 0, 1])
    assert np.allclose(geometry.camera_rotation(0, a, 0) @ [1, 0, 0], [1, 0, 0])
    assert np.allclose(geometry.camera_rotation(0, 0, a) @ [0, 1, 0], [0, 1, 0])
    e = np.random.default_rng(0).uniform(-1, 1, (20, 3))
    ref = np.stack([rot_x(x[0]) @ rot_y(x[1]) @ rot_z(x[2]) for x in e])
    np.testing.assert_allclose(euler_xyz(e), ref, atol=1e-12)


def test_quaternion_path_matches_matrices():
    rng = np.random.default_rng(4)
    e = rng.uniform(-3, 3, (500, 3))
    e[:3] = 0
    e[3] = [np.pi, 0, 0]
    a = quat_to_axis_angle(euler_xyz_quat(e))
    np.testing.assert_allclose(axis_angle_to_matrix(a), euler_xyz(e), atol=1e-12)
    assert (np.linalg.norm(a, axis=1) <= np.pi + 1e-12).all()


def test_canonical_transform_removes_heading_keeps_lean():
    rng = np.random.default_rng(0)
    h = rng.uniform(-np.pi, np.pi, 50)
    # a swing: rotation about a horizontal axis (no twist about the vertical)
    swing = np.stack([rng.uniform(-0.5, 0.5, 50), np.zeros(50), rng.uniform(-0.3, 0.3, 50)], 1)
    lean = axis_angle_to_matrix(swing)
    world = rot_y(h) @ lean
    np.testing.assert_allclose(geometry.heading_angle(rot_y(h)), h, atol=1e-9)
    cam = geometry.canonical_transform(world) @ world
    # upright and facing the camera: body up (+y) maps to image up (-y), front (+z) to -z
    up, front = cam[:, :, 1], cam[:, :, 2]
    assert (up[:, 1] < -0.7).all() and (front[:, 2] < -0.7).all()
    # heading of the canonical body (back in the y-up frame) is zero; the lean survives
    back = geometry.CANONICAL.T @ cam
    np.testing.assert_allclose(geometry.heading_angle(back), 0, atol=1e-9)
    np.testing.assert_allclose(back, lean, atol=1e-9)


def test_fit_camera_centres_and_scales_exactly():
    rng = np.random.default_rng(1)
    pts = rng.normal(0, 0.5, (30, 17, 3))
    cam = recipe.fit_camera(pts, 224, 0.1)
    uv = recipe.project(pts, cam)
    lo, hi = uv.min(1), uv.max(1)
    np.testing.assert_allclose((lo + hi) / 2, 112, atol=1e-9)
    np.testing.assert_allclose((hi - lo).max(1), 224 * 0.8, atol=1e-9)


def test_similarity_keeps_inputs_targets_and_camera_consistent():
    rng = np.random.default_rng(2)
    pts = rng.normal(0, 0.5, (40, 17, 3))
    keys = R.sample_key(3, np.arange(40))
    cam = recipe.fit_camera(pts, 224, 0.1)
    a, d = recipe.sample_similarity(keys, (0.9, 1.1), 20.0)
    cam2 = recipe.apply_similarity_to_camera(cam, a, d, 224)
    direct = a[:, None, None] * (recipe.project(pts, cam) - 112) + 112 + d[:, None]
    np.testing.assert_allclose(recipe.project(pts, cam2), direct, atol=1e-9)
    assert (0.9 <= a).all() and (a <= 1.1).all() and (np.abs(d) <= 20).all()


def test_detector_noise_and_dropout():
    keys = R.sample_key(0, np.arange(4000))
    tgt = np.full((4000, 17, 2), 100.0)
    clean = recipe.detector_noise(keys, tgt, 0, "uniform", 0, 0, 0)
    np.testing.assert_array_equal(clean[..., :2], tgt)
    assert (clean[..., 2] == 1).all()
    noisy = recipe.detector_noise(keys, tgt, 3.0, "uniform", 0, 0, 0.1)
    vis = noisy[..., 2]
    assert abs((vis == 0).mean() - 0.1) < 0.01
    assert (noisy[..., :2][vis == 0] == 0).all()  # dropped keypoints carry no position
    err = (noisy[..., :2] - tgt)[vis == 1]
    assert abs(err.std() - 3.0) < 0.1 and abs(err.mean()) < 0.05
    oks = recipe.detector_noise(keys, tgt, 3.0, "coco_oks", 0, 0, 0)
    s = (oks[..., :2] - tgt).std(axis=(0, 2))
    assert s[0] < s[11]  # the nose is more precise than the hips


@pytest.mark.parametrize("n,f,fps", [(241, 120.00004577636719, 10), (240, 119.99996, 10), (150, 59.94005994, 10),
                                     (100, 30.0, 10), (7, 30.0, 10), (50, 10.0, 30), (1, 120.0, 10),
                                     (1000, 100.0, 25)])
def test_subsample_by_time(n, f, fps):
    k = subsample_count(n, f, fps)
    assert k == expected_count(n, f, fps)
    frames = subsample_frames(np.arange(k), f, fps, n)
    assert frames.max() <= n - 1 and (np.diff(frames) > 0).all()
    if fps < f:  # frame k is the one nearest in time to k / fps
        np.testing.assert_array_less(np.abs(frames / f - np.arange(k) / fps), 0.5 / f + 1e-9)


def test_config_defaults_are_the_paper():
    c = GenerateConfig()
    assert c.rotation.roll_deg == (-30, 30) and c.rotation.pitch_deg == (-30, 30) and c.rotation.yaw_deg == (-60, 60)
    assert c.jitter.shift_px == 20 and c.jitter.scale == (0.9, 1.1) and c.crop.size == 224
    assert c.source.kind == "procedural" and c.source.fps == 10 and c.samples_per_shard == 4096
    assert c.body.keypoints == "coco17" and c.vertices == "float16" and c.noise.std_px == 0
    assert not c.silhouettes and c.images == "none"
    assert GenerateConfig.from_dict(c.to_dict()).hash == c.hash


def test_config_yaml_and_errors(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("seed: 5\nrotation:\n  yaw_deg: [-90, 90]\nnoise:\n  dropout_prob: 0.1\n")
    c = load_yaml(p)
    assert c.seed == 5 and c.rotation.yaw_deg == (-90.0, 90.0) and c.noise.dropout_prob == 0.1
    p.write_text("rotation:\n  yew_deg: [-90, 90]\n")
    with pytest.raises(ConfigError, match="yew_deg"):
        load_yaml(p)
    with pytest.raises(ConfigError, match="dropout_prob"):
        GenerateConfig.from_dict({"noise": {"dropout_prob": 2}})
    with pytest.raises(ConfigError, match="primitives"):
        GenerateConfig.from_dict({"source": {"primitives": ["fly"]}})
