"""The numpy body layer against smplx, and its own invariants."""
import numpy as np
import pytest
import torch
from conftest import random_inputs
from model_writers import random_model, smplh_parents, smplx_parents, write_chumpy_pkl, write_npz

from smpl_layer import BodyModel, rotate_about_pelvis
from smpl_layer.rotations import axis_angle_to_matrix, matrix_to_axis_angle

smplx = pytest.importorskip("smplx")
from smplx.utils import Struct  # noqa: E402

TOL = 1e-5  # metres


def _smplx_smpl(arrays, num_betas):
    return smplx.SMPL(model_path="", data_struct=Struct(**arrays), num_betas=num_betas)


@pytest.mark.parametrize("kind", ["npz", "pkl"])
def test_matches_smplx(kind, smpl_files, smpl_arrays, rng):
    model = BodyModel.load(smpl_files[kind])
    ref = _smplx_smpl(smpl_arrays, 10)
    for n_betas in (10, 4):
        pose, betas, trans = random_inputs(rng, 8, 24, n_betas)
        out = model(pose, betas, trans)
        with torch.no_grad():
            r = ref(global_orient=torch.from_numpy(pose[:, :3]), body_pose=torch.from_numpy(pose[:, 3:]),
                    betas=torch.from_numpy(np.pad(betas, ((0, 0), (0, 10 - n_betas)))),
                    transl=torch.from_numpy(trans))
        assert out.vertices.dtype == np.float32 and out.vertices.shape == (8, 6890, 3)
        assert np.abs(out.vertices - r.vertices.numpy()).max() < TOL
        assert np.abs(out.joints - r.joints[:, :24].numpy()).max() < TOL


def test_pkl_and_npz_identical(smpl_files):
    a, b = BodyModel.load(smpl_files["pkl"]), BodyModel.load(smpl_files["npz"])
    for key in ("v_template", "shapedirs", "posedirs", "J_regressor", "weights", "parents", "faces"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
    assert a.parents[0] == -1 and a.model_type == "smpl"
    assert a.v_template.dtype == np.float32


def test_pickle_needs_no_chumpy(smpl_files):
    import pickle
    import sys
    assert "chumpy" not in sys.modules
    with pytest.raises(ModuleNotFoundError, match="chumpy"):
        with open(smpl_files["pkl"], "rb") as f:
            pickle.load(f, encoding="latin1")
    BodyModel.load(smpl_files["pkl"])
    assert "chumpy" not in sys.modules


def test_folder_and_gender(smpl_files, tmp_path, smpl_arrays):
    m = BodyModel.load(smpl_files["dir"], gender="neutral")
    assert m.model_type == "smpl" and m.gender == "neutral"
    (tmp_path / "smplh" / "female").mkdir(parents=True)
    write_npz(tmp_path / "smplh" / "female" / "model.npz", random_model(300, 16, smplh_parents(), seed=3))
    m = BodyModel.load(tmp_path, gender="female")
    assert m.model_type == "smplh" and m.num_joints == 52 and m.num_betas == 16
    write_chumpy_pkl(tmp_path / "basicModel_m_lbs_10_207_0_v1.0.0.pkl", random_model(300, seed=4))
    assert BodyModel.load(tmp_path, gender="male").model_type == "smpl"


def test_smplh_matches_smplx(tmp_path, rng):
    arrays = random_model(1500, 16, smplh_parents(), seed=5)
    path = write_npz(tmp_path / "model.npz", arrays)
    model = BodyModel.load(path)
    assert (model.model_type, model.num_joints, model.num_betas) == ("smplh", 52, 16)
    hands = {k: np.zeros((45, 45)) for k in ("hands_componentsl", "hands_componentsr")}
    hands.update({k: np.zeros(45) for k in ("hands_meanl", "hands_meanr")})
    vids = {k: i for i, k in enumerate(["nose", "reye", "leye", "rear", "lear", "LBigToe", "LSmallToe", "LHeel",
                                        "RBigToe", "RSmallToe", "RHeel", "lthumb", "lindex", "lmiddle", "lring",
                                        "lpinky", "rthumb", "rindex", "rmiddle", "rring", "rpinky"])}
    # smplx uses at most 10 betas of a 16-beta SMPL+H file; compare on those.
    ref = smplx.SMPLH(model_path="", data_struct=Struct(**arrays, **hands), num_betas=10, use_pca=False,
                      flat_hand_mean=True, vertex_ids=vids)
    pose, betas, trans = random_inputs(rng, 4, 52, 10)
    out = model(pose, betas, trans)
    t = torch.from_numpy
    with torch.no_grad():
        r = ref(global_orient=t(pose[:, :3]), body_pose=t(pose[:, 3:66]), left_hand_pose=t(pose[:, 66:111]),
                right_hand_pose=t(pose[:, 111:]), betas=t(betas), transl=t(trans))
    assert np.abs(out.vertices - r.vertices.numpy()).max() < TOL
    assert np.abs(out.joints - r.joints[:, :52].numpy()).max() < TOL


def test_smplx_layout_body_joints(tmp_path, rng):
    arrays = random_model(800, 400, smplx_parents(), seed=6)  # 300 shape + 100 expression directions
    model = BodyModel.load(write_npz(tmp_path / "SMPLX_NEUTRAL.npz", arrays))
    assert (model.model_type, model.num_joints, model.num_betas) == ("smplx", 55, 300)
    pose, betas, _ = random_inputs(rng, 2, 55, 10)
    out = model(pose, betas)
    assert out.joints.shape == (2, 55, 3) and out.vertices.shape == (2, 800, 3)
    # Shape uses only the first 300 directions, never the expression ones.
    np.testing.assert_allclose(model.shapedirs, arrays["shapedirs"][:, :, :300], rtol=0, atol=1e-7)


def test_rotmats_equal_axis_angle(smpl_files, rng):
    model = BodyModel.load(smpl_files["npz"])
    pose, betas, trans = random_inputs(rng, 6, 24, 10, scale=1.0)
    R = axis_angle_to_matrix(pose.reshape(6, 24, 3)).astype(np.float32)
    a, b = model(pose, betas, trans), model(R, betas, trans)
    assert np.abs(a.vertices - b.vertices).max() < 1e-5
    assert np.abs(a.joints - b.joints).max() < 1e-5


def test_axis_angle_round_trip(rng):
    aa = rng.normal(0, 1.5, (500, 3))
    aa = np.concatenate([aa, [[0, 0, 0], [1e-9, 0, 0], [np.pi - 1e-7, 0, 0], [0, 0, np.pi]]])
    R = axis_angle_to_matrix(aa)
    np.testing.assert_allclose(axis_angle_to_matrix(matrix_to_axis_angle(R)), R, atol=1e-6)


def test_joints_only_equals_full(smpl_files, rng):
    model = BodyModel.load(smpl_files["npz"])
    pose, betas, trans = random_inputs(rng, 5, 24, 10)
    full = model(pose, betas, trans)
    fast = model(pose, betas, trans, return_vertices=False)
    assert fast.vertices is None
    assert np.abs(full.joints - fast.joints).max() < 1e-6


def test_keypoint_subset_equals_full(smpl_files, rng):
    model = BodyModel.load(smpl_files["npz"])
    reg = np.zeros((17, model.num_vertices), np.float32)
    left = np.nonzero(model.v_template[:, 0] > 0.05)[0]
    right = np.nonzero(model.v_template[:, 0] < -0.05)[0]
    for k in range(17):  # odd COCO rows are left, even rows right (nose is row 0)
        pool = left if k % 2 == 1 else right
        ids = rng.choice(pool, 6, replace=False)
        reg[k, ids] = rng.dirichlet(np.ones(6))
    model.add_keypoint_set("coco17", reg)
    pose, betas, trans = random_inputs(rng, 7, 24, 10)
    kp = model.keypoints(pose, betas, trans, "coco17")
    full = model(pose, betas, trans).vertices
    assert kp.shape == (7, 17, 3) and kp.dtype == np.float32
    assert np.abs(kp - reg @ full).max() < 1e-5
    np.testing.assert_array_equal(model.keypoints(pose, betas, trans, "smpl24"),
                                  model(pose, betas, trans, return_vertices=False).joints)


def test_regressor_side_check_warns(smpl_files, tmp_path, rng):
    model = BodyModel.load(smpl_files["npz"])
    V = model.num_vertices
    x = model.v_template[:, 0]
    reg = np.zeros((17, V), np.float32)
    names = ["pelvis", "R_hip", "R_knee", "R_ankle", "L_hip", "L_knee", "L_ankle", "spine", "thorax", "neck",
             "head", "L_shoulder", "L_elbow", "L_wrist", "R_shoulder", "R_elbow", "R_wrist"]
    for k, n in enumerate(names):
        reg[k, np.argmax(x) if n.startswith("L_") else np.argmin(x) if n.startswith("R_") else 0] = 1
    good = tmp_path / "J_regressor_h36m.npy"
    np.save(good, reg)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model.add_keypoint_set("h36m17", good)
    swapped = reg.copy()
    swapped[[1, 2, 3, 4, 5, 6]] = reg[[4, 5, 6, 1, 2, 3]]  # the known public leg swap
    bad = tmp_path / "J_regressor_h36m_swapped.npy"
    np.save(bad, swapped)
    with pytest.warns(UserWarning, match=r"J_regressor_h36m_swapped.npy.*swapped.*hip"):
        model.add_keypoint_set("h36m17", bad)


def test_global_rotation_is_exact(smpl_files, rng):
    model = BodyModel.load(smpl_files["npz"])
    pose, betas, trans = random_inputs(rng, 6, 24, 10, scale=0.6)
    R = axis_angle_to_matrix(rng.normal(0, 1.0, (6, 3)))
    before = model(pose, betas, trans)
    root, new_trans = rotate_about_pelvis(model, pose[:, :3], trans, R, betas)
    pose2 = pose.copy()
    pose2[:, :3] = root
    after = model(pose2, betas, new_trans)
    expect = np.einsum("bij,bvj->bvi", R, before.vertices)
    assert np.abs(after.vertices - expect).max() < 1e-5
    assert np.abs(after.joints - np.einsum("bij,bvj->bvi", R, before.joints)).max() < 1e-5
    # A plain root rotation without the pelvis offset is not exact: the helper matters.
    naive = model(pose2, betas, (R @ trans[..., None])[..., 0])
    assert np.abs(naive.vertices - expect).max() > 1e-3
