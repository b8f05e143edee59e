"""AMASS files as found in the wild: layouts, quirks, pose mapping, frames, splits, bad files."""
import numpy as np
import pytest
from synth_helpers import scratch, tmp_path, write_corrupt, write_model, write_shape_files, write_smplh, write_smplx  # noqa: F401

from smpl_layer import BodyModel, rotate_about_pelvis
from smpl_layer.rotations import axis_angle_to_matrix
from synth.geometry import Z_UP_TO_Y_UP
from synth.motion import amass


@pytest.fixture
def tree(tmp_path):
    write_smplh(tmp_path / "CMU/01/01_01_poses.npz", gender="female", as_bytes=False)
    write_smplh(tmp_path / "CMU/01/01_02_poses.npz", n=100, fps=30.0, gender="male", as_bytes=True, dmpls=False,
                num_betas=10, rate_key="mocap_frame_rate")
    write_smplx(tmp_path / "HDM05/bk/walk_stageii.npz")       # newer release name of MPI_HDM05 (val)
    write_smplh(tmp_path / "Transitions_mocap/t/a_poses.npz", n=40)  # test split
    write_shape_files(tmp_path / "CMU/01")
    write_corrupt(tmp_path / "CMU/02/02_01_poses.npz")
    write_corrupt(tmp_path / "CMU/02/02_02_poses.npz", "nan")
    write_corrupt(tmp_path / "CMU/02/02_03_poses.npz", "shape")
    return tmp_path


def test_variants_read_and_bad_files_skipped_with_a_reason(tree):
    src = amass.AmassSource(tree)
    names = [s.name for s in src.sequences()]
    assert names == ["CMU/01/01_01_poses.npz", "CMU/01/01_02_poses.npz", "HDM05/bk/walk_stageii.npz",
                     "Transitions_mocap/t/a_poses.npz"]  # no shape.npz, no *_stagei.npz
    info = {s.name: s for s in src.sequences()}
    assert info["CMU/01/01_01_poses.npz"].gender == "female"          # str gender
    assert info["CMU/01/01_02_poses.npz"].gender == "male"            # bytes gender
    assert info["HDM05/bk/walk_stageii.npz"].gender == "male"
    assert info["CMU/01/01_01_poses.npz"].fps == pytest.approx(120.00004577636719)
    assert info["HDM05/bk/walk_stageii.npz"].fps == pytest.approx(59.94005994)   # mocap_frame_rate
    skipped = {s.path: s.reason for s in src.skipped()}
    assert set(skipped) == {"CMU/02/02_01_poses.npz", "CMU/02/02_02_poses.npz", "CMU/02/02_03_poses.npz"}
    assert "zip" in skipped["CMU/02/02_01_poses.npz"] and "NaN" in skipped["CMU/02/02_02_poses.npz"]
    assert "(30, 99)" in skipped["CMU/02/02_03_poses.npz"]


def test_split_and_subsets(tree):
    assert [s.name for s in amass.AmassSource(tree, split="val").sequences()] == ["HDM05/bk/walk_stageii.npz"]
    assert [s.name for s in amass.AmassSource(tree, split="test").sequences()] == ["Transitions_mocap/t/a_poses.npz"]
    assert {s.name.split("/")[0] for s in amass.AmassSource(tree, split="train").sequences()} == {"CMU"}
    assert {s.name.split("/")[0] for s in amass.AmassSource(tree, subsets=["MPI_HDM05", "CMU"]).sequences()} == \
        {"CMU", "HDM05"}  # old and new names of a subset match
    assert {s.name.split("/")[0] for s in amass.AmassSource(tree, exclude_subsets=["cmu"]).sequences()} == \
        {"HDM05", "Transitions_mocap"}
    assert amass.split_of("BioMotionLab_NTroje") == "train" and amass.split_of("MPI_mosh") == "val"
    assert amass.split_of("SSM") == "test"


def test_smplh_and_smplx_to_smpl_pose_mapping():
    p = np.arange(156, dtype=np.float64)[None]
    q = amass.to_smpl_pose(p)
    np.testing.assert_array_equal(q[0, :66], p[0, :66])
    np.testing.assert_array_equal(q[0, 66:69], p[0, 66:69])      # SMPL-H joint 22 (left index1)
    np.testing.assert_array_equal(q[0, 69:72], p[0, 111:114])    # SMPL-H joint 37 (right index1)
    assert not np.array_equal(q, p[:, :72])                       # the known bug
    x = np.arange(165, dtype=np.float64)[None]
    r = amass.to_smpl_pose(x)
    np.testing.assert_array_equal(r[0, 66:69], x[0, 75:78])      # SMPL-X joint 25
    np.testing.assert_array_equal(r[0, 69:72], x[0, 120:123])    # SMPL-X joint 40
    b = amass.to_smpl_pose(np.ones((1, 66)))
    np.testing.assert_array_equal(b[0, 66:], 0)


def test_z_up_to_y_up_matches_rotating_the_mesh(scratch):
    m = BodyModel.load(write_model(scratch / "with_posedirs.npz", posedirs=True))
    rng = np.random.default_rng(0)
    pose = rng.normal(0, 0.3, (5, 72)).astype(np.float32)
    trans = rng.normal(0, 1, (5, 3)).astype(np.float32)
    betas = rng.normal(0, 1, (5, 10)).astype(np.float32)
    j0 = m.rest_joints(betas[:1])[0, 0]
    root, t = amass.z_up_to_y_up(pose[:, :3], trans, j0)
    y_up = pose.copy()
    y_up[:, :3] = root
    b1 = np.repeat(betas[:1], 5, 0)
    a = m(y_up, b1, t.astype(np.float32)).vertices
    ref = m(pose, b1, trans).vertices @ Z_UP_TO_Y_UP.T.astype(np.float32)
    np.testing.assert_allclose(a, ref, atol=1e-4)
    r2, t2 = rotate_about_pelvis(m, pose[:, :3], trans, Z_UP_TO_Y_UP, b1)
    np.testing.assert_allclose(axis_angle_to_matrix(root), axis_angle_to_matrix(r2.astype(np.float64)), atol=1e-5)
    np.testing.assert_allclose(t, t2, atol=1e-5)


def test_load_gives_upright_y_up_frames(tree):
    src = amass.AmassSource(tree)
    mo = src.load(0, np.array([0, 12, 240]))
    assert mo.pose.shape == (3, 72) and mo.trans.shape == (3, 3) and mo.betas.shape == (16,)
    up = axis_angle_to_matrix(mo.pose[:, :3].astype(np.float64))[:, :, 1]
    assert (up[:, 1] > 0.9).all()  # the written z-up bodies stand up along +y after conversion


def test_gender_variants():
    assert amass.parse_gender(np.array("female")) == "female"
    assert amass.parse_gender(np.array(b"male")) == "male"
    assert amass.parse_gender(np.array([b"female"])) == "female"
    assert amass.parse_gender("Neutral ") == "neutral"
    assert amass.parse_gender(np.array("unknown")) == "neutral"


def test_scan_cache_reused_and_invalidated(tree, scratch):
    cache = scratch / "scan.json"
    a = amass.AmassSource(tree, cache_path=cache)
    msgs = []
    b = amass.AmassSource(tree, cache_path=cache, log=msgs.append)
    assert msgs == [] and [s.name for s in a.sequences()] == [s.name for s in b.sequences()]
    write_smplh(tree / "CMU/01/01_01_poses.npz", n=50)  # changed file: rescanned
    c = amass.AmassSource(tree, cache_path=cache, log=msgs.append)
    assert len(msgs) == 1 and c.sequences()[0].num_frames == 50
