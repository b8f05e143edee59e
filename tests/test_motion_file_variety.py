"""Pose variety: mirrored frames are mirror images, sampled and perturbed poses stay within the joint limits."""
import numpy as np
import pytest
from motion_set_helpers import procedural_clips, write_procedural_set
from scipy.spatial.transform import Rotation
from synth_helpers import scratch, tmp_path  # noqa: F401

from smpl_layer import SMPL_JOINTS, SMPL_PARENTS, BodyModel
from smpl_layer.keypoints import SMPL24_FLIP
from synth.config import PoseVarietyConfig
from synth.motion import pose_variety as pv
from synth.motion.motion_file import read_motion_set
from synth.motion.motion_file_source import MotionFileSource
from synth.motion.procedural import limits, skeleton

M = np.array([-1.0, 1.0, 1.0])  # the sagittal mirror x -> -x (left is +x)


def _fk(pose, rest):
    """Independent forward kinematics: (n, 72) axis-angle, (24, 3) rest joints -> (n, 24, 3) joints."""
    rot = Rotation.from_rotvec(np.asarray(pose, np.float64).reshape(-1, 3)).as_matrix().reshape(-1, 24, 3, 3)
    G = [None] * 24
    out = np.zeros((len(pose), 24, 3))
    for j in range(24):
        p = SMPL_PARENTS[j]
        if p < 0:
            G[j], out[:, j] = rot[:, j], rest[j]
        else:
            G[j] = G[p] @ rot[:, j]
            out[:, j] = out[:, p] + np.einsum("nij,j->ni", G[p], rest[j] - rest[p])
    return out


def _euler_deg(pose):
    """Both xyz Euler solutions (2, n, 24, 3) in degrees, from scipy (intrinsic XYZ: R = Rx Ry Rz)."""
    e = Rotation.from_rotvec(np.asarray(pose, np.float64).reshape(-1, 3)).as_euler("XYZ", degrees=True)
    e = e.reshape(-1, 24, 3)
    alt = (e + [180.0, 0.0, 180.0]) * [1, -1, 1] + [0, 180.0, 0]
    return np.stack([e, (alt + 180.0) % 360.0 - 180.0])


def _within(pose, lo=limits.LIMITS_LO, hi=limits.LIMITS_HI, tol=1e-3):
    """(n, 24) bool: joint inside [lo, hi] (degrees) under one of its two Euler solutions."""
    e = _euler_deg(pose)
    return np.any(np.all((e >= lo - tol) & (e <= hi + tol), axis=-1), axis=0)


def test_mirror_joint_table():
    names = [SMPL_JOINTS[j] for j in SMPL24_FLIP]
    assert names[SMPL_JOINTS.index("L_wrist")] == "R_wrist" and names[SMPL_JOINTS.index("R_hip")] == "L_hip"
    assert names[SMPL_JOINTS.index("spine2")] == "spine2"


def test_mirrored_joints_are_the_mirror_image():
    clips = procedural_clips(num=6, perturbation_deg=25.0)
    pose = np.concatenate([c.pose for c in clips]).astype(np.float64)
    trans = np.concatenate([c.trans for c in clips]).astype(np.float64)
    assert np.abs(pose[:, 3:]).max() > 1.0
    # a left/right-symmetric skeleton, independent kinematics: exact
    rest = skeleton.REST_JOINTS.copy()
    np.testing.assert_allclose(rest[SMPL24_FLIP] * M, rest, atol=1e-12)
    j = _fk(pose, rest) + trans[:, None]
    jm = _fk(pv.mirror_pose(pose), rest) + pv.mirror_trans(trans)[:, None]
    np.testing.assert_allclose(jm, j[:, SMPL24_FLIP] * M, atol=1e-9)
    np.testing.assert_array_equal(pv.mirror_pose(pv.mirror_pose(pose)), pose)
    # the open model (symmetric to ~0.4 mm at rest): within a millimetre
    m = BodyModel.load("open")
    b = np.zeros((len(pose), 10), np.float32)
    j = m(pose.astype(np.float32), b, trans.astype(np.float32), return_vertices=False).joints
    jm = m(pv.mirror_pose(pose).astype(np.float32), b, pv.mirror_trans(trans).astype(np.float32),
           return_vertices=False).joints
    err = np.linalg.norm(jm - j[:, SMPL24_FLIP] * M, axis=-1)
    assert err.max() < 1e-3


def test_random_poses_within_joint_limits_and_deterministic():
    frames = np.arange(1500)
    pose = pv.random_poses(7, 0, frames)
    assert pose.shape == (1500, 72) and pose.dtype == np.float32
    np.testing.assert_array_equal(pose[:, :3], 0.0)     # upright root
    assert _within(pose)[:, 1:].all()
    e = _euler_deg(pose)[0]
    assert e[:, 4, 0].min() < 10 and e[:, 4, 0].max() > 130  # the knee's range is covered, not one pose
    rot = Rotation.from_rotvec(pose.reshape(-1, 3).astype(np.float64)).as_matrix().reshape(-1, 24, 3, 3)
    assert not skeleton.collisions(skeleton.forward_kinematics(rot)).any()
    assert len(np.unique(pose, axis=0)) == 1500
    np.testing.assert_array_equal(pv.random_poses(7, 0, frames[[900, 3]]), pose[[900, 3]])  # frame by frame
    np.testing.assert_array_equal(pv.random_poses(7, 0, frames), pose)
    assert not np.allclose(pv.random_poses(8, 0, frames[:5]), pose[:5])
    assert not np.allclose(pv.random_poses(7, 1, frames[:5]), pose[:5])


def test_perturbed_frames_stay_within_limits_widened_to_the_real_pose():
    clips = procedural_clips(num=8, perturbation_deg=30.0)
    pose = np.concatenate([c.pose for c in clips])
    t = np.arange(len(pose)) / 30.0
    params = pv.perturbation(3, 11, 20.0)
    out = pv.perturb(pose, t, params)
    real = _euler_deg(pose)[0]
    # widened limits: the real angle may lie outside a conservative limit; never pushed further out
    inside = _within(out, np.minimum(limits.LIMITS_LO, real), np.maximum(limits.LIMITS_HI, real))
    assert inside[:, 1:].all()
    R0 = Rotation.from_rotvec(pose.reshape(-1, 3).astype(np.float64))
    R1 = Rotation.from_rotvec(out.reshape(-1, 3).astype(np.float64))
    moved = np.degrees((R0.inv() * R1).magnitude()).reshape(-1, 24)
    np.testing.assert_allclose(moved[:, 0], 0.0, atol=1e-3)   # the root is not perturbed
    assert 5.0 < np.median(moved[:, 1:]) < 40.0
    np.testing.assert_array_equal(pv.perturb(pose[40:41], t[40:41], params), out[40:41])
    np.testing.assert_array_equal(pv.perturb(pose, t, pv.perturbation(3, 11, 20.0)), out)
    none = pv.perturb(pose, t, pv.perturbation(3, 11, 0.0))
    R2 = Rotation.from_rotvec(none.reshape(-1, 3).astype(np.float64))
    assert np.degrees((R0.inv() * R2).magnitude()).max() < 0.01


def test_source_with_variety(tmp_path):
    path, clips = write_procedural_set(tmp_path / "v.npz", num=6)
    ms = read_motion_set(path)
    v = PoseVarietyConfig(mirror=True, perturbed_copies=1, random_poses=120, seed=5)
    src = MotionFileSource(path, None, v, seed=0, fps=10.0)
    names = [s.name for s in src.sequences()]
    assert names == ms.names + [n + "~mirror" for n in ms.names] + [n + "~perturbed-1" for n in ms.names] + \
        ["random-pose/00000", "random-pose/00001"]
    assert [s.num_frames for s in src.sequences()][-2:] == [100, 20]
    assert src.sequences()[-1].fps == 10.0
    f = np.array([0, 5, 9])
    mirror = src.load(len(ms.names) + 2, f)
    np.testing.assert_array_equal(mirror.pose, pv.mirror_pose(ms.clip(2, f)[0]))
    np.testing.assert_array_equal(mirror.trans, pv.mirror_trans(ms.clip(2, f)[1]))
    rnd = src.load(len(names) - 1, np.array([3]))
    np.testing.assert_array_equal(rnd.pose, pv.random_poses(5, 1, [3]))
    # a clip gets the same perturbed copy whatever the split selected
    c = next(i for i, s in enumerate(ms.split) if s == "val")
    val = MotionFileSource(path, "val", v, seed=0)
    k = [s.name for s in val.sequences()].index(ms.names[c] + "~perturbed-1")
    pert_all = src.load(names.index(ms.names[c] + "~perturbed-1"), f).pose
    np.testing.assert_array_equal(val.load(k, f).pose, pert_all)
    assert not np.allclose(pert_all, ms.clip(c, f)[0])


@pytest.mark.parametrize("bad", [dict(perturbed_copies=-1), dict(random_poses=-3), dict(perturbed_copies=1024)])
def test_variety_config_checked(bad):
    from synth.config import ConfigError, GenerateConfig
    d = {"source": {"kind": "cmu", "pose_variety": bad}}
    with pytest.raises(ConfigError, match="pose_variety"):
        GenerateConfig.from_dict(d)
    with pytest.raises(ConfigError, match="option of the motion-file and cmu sources"):
        GenerateConfig.from_dict({"source": {"pose_variety": {"mirror": True}}})
