"""Every path of the body layer against its plain reference implementation (tests/reference_layer.py).

The layer is arranged for speed (fewer calls in Rodrigues and forward kinematics, reused
scratch arrays, contiguous reductions) with the reference's arithmetic. Generated
datasets depend on that (the same seed must give the same bytes), so each path is
checked to 1e-6 m and to the bit, at batch sizes that hit every chunking case.
"""
import numpy as np
import pytest
from conftest import random_inputs
from model_writers import random_model, smplh_parents, write_npz
from reference_layer import ReferenceLayer
from reference_layer import axis_angle_to_matrix as ref_axis_angle_to_matrix

from smpl_layer import BodyModel
from smpl_layer.rotations import axis_angle_to_matrix

TOL = 1e-6  # metres


def _same(got, ref):
    assert got.dtype == ref.dtype and got.shape == ref.shape
    assert np.abs(got.astype(np.float64) - ref).max() <= TOL
    assert got.tobytes() == ref.tobytes()  # the same bits: generated datasets stay reproducible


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
def test_every_path_equals_the_reference_implementation(models, name, B, rng):
    m = models[name]
    ref = ReferenceLayer(m)
    pose, betas, trans = _inputs(rng, m, B)
    v_ref, j_ref = ref(pose, betas, trans)
    out = m(pose, betas, trans)
    _same(out.vertices, v_ref)
    _same(out.joints, j_ref)
    _same(m(pose, betas, trans, return_vertices=False).joints, j_ref)  # joints only
    _same(m(pose, betas).vertices, ref(pose, betas)[0])  # no translation
    rot = ref_axis_angle_to_matrix(pose.reshape(B, m.num_joints, 3)).astype(np.float32)
    _same(m(rot, betas, trans).vertices, ref(rot, betas, trans)[0])  # rotation-matrix input
    for kset in ("coco17", "smpl24"):  # only the regressor's vertices skinned / the joints themselves
        kp, joints = m.keypoints(pose, betas, trans, kset, return_joints=True)
        kp_ref, j_ref2 = ref.keypoints(pose, betas, trans, kset)
        _same(kp, kp_ref)
        _same(joints, j_ref2)


def test_rodrigues_equals_the_reference_implementation(rng):
    aa = np.concatenate([rng.normal(0, s, (4000, 3)) for s in (1e-5, 0.3, 2.0, 6.0)])
    aa[::5] *= 1e-6  # mixes the series branch into the same call
    aa = np.concatenate([aa, [[0, 0, 0], [-0.0, 0, 0], [np.pi, 0, 0], [0, 0, -np.pi]]])
    for dtype in (np.float64, np.float32):
        for shape in ((-1, 3), (2, -1, 3)):
            x = aa.astype(dtype).reshape(shape)
            got, ref = axis_angle_to_matrix(x), ref_axis_angle_to_matrix(x)
            assert got.dtype == ref.dtype == dtype
            assert got.tobytes() == ref.tobytes()


@pytest.mark.parametrize("name", ["smpl", "no_posedirs", "smplh"])
@pytest.mark.parametrize("B", [1, 9, 65])
def test_keypoints_with_the_mesh_in_one_call(models, name, B, rng):
    """``keypoint_set=``: with the mesh, the regressor applied to the returned vertices (what the
    generator stores: the same bits); without it, the subset path of ``keypoints``."""
    m = models[name]
    ref = ReferenceLayer(m)
    pose, betas, trans = _inputs(rng, m, B)
    v_ref, j_ref = ref(pose, betas, trans)
    reg = m.keypoint_set("coco17").regressor
    vids = np.nonzero(np.any(reg != 0, axis=0))[0]
    out = m(pose, betas, trans, keypoint_set="coco17")
    _same(out.vertices, v_ref)
    _same(out.joints, j_ref)
    _same(out.keypoints, np.matmul(np.ascontiguousarray(reg[:, vids]), v_ref[:, vids]))
    kp_ref, _ = ref.keypoints(pose, betas, trans, "coco17")
    assert np.abs(out.keypoints - kp_ref).max() <= TOL
    bare = m(pose, betas, trans, return_vertices=False, keypoint_set="coco17")
    assert bare.vertices is None
    _same(bare.keypoints, kp_ref)
    _same(bare.joints, j_ref)
    joints_set = m(pose, betas, trans, keypoint_set="smpl24")
    _same(joints_set.keypoints, j_ref[:, m.keypoint_set("smpl24").joint_ids])
    assert m(pose, betas, trans).keypoints is None


def test_a_keypoint_set_registered_again_is_the_one_used(models, rng):
    m = models["smpl"]
    pose, betas, trans = _inputs(rng, m, 3)
    reg = np.zeros((2, m.num_vertices), np.float32)
    reg[0, 5] = reg[1, 7] = 1.0
    m.add_keypoint_set("pair", reg, ["a", "b"])
    reg2 = np.zeros_like(reg)
    reg2[0, 11] = reg2[1, 13] = 1.0
    m.add_keypoint_set("pair", reg2, ["a", "b"])
    out = m(pose, betas, trans, keypoint_set="pair")
    np.testing.assert_array_equal(out.keypoints, out.vertices[:, [11, 13]])


def test_vertex_labels_and_the_picklable_rest_pelvis(models, rng):
    import pickle
    m = models["smplh"]
    labels = m.vertex_labels
    assert labels.shape == (m.num_vertices,)
    np.testing.assert_array_equal(labels, np.asarray(m.weights).argmax(axis=1))
    assert m.vertex_labels is labels  # computed once
    fn = pickle.loads(pickle.dumps(m.rest_pelvis()))
    for n in (3, m.num_betas, m.num_betas + 4):  # extra betas beyond the model's are ignored
        b = rng.normal(0, 1, n).astype(np.float32)
        want = m.rest_joints(b[None, :min(n, m.num_betas)])[0, 0]
        assert fn(b).dtype == np.float64 and fn(b).tobytes() == want.tobytes()


def test_vertices_written_into_a_reused_buffer(models, rng):
    m = models["smpl"]
    buf = np.full((70, m.num_vertices, 3), np.nan, np.float32)
    for B in (65, 3):  # a buffer used again, for a smaller batch (a leading slice stays contiguous)
        pose, betas, trans = _inputs(rng, m, B)
        out = m(pose, betas, trans, keypoint_set="coco17", vertices_out=buf[:B])
        assert np.shares_memory(out.vertices, buf)
        want = m(pose, betas, trans, keypoint_set="coco17")
        _same(out.vertices, want.vertices)
        _same(out.keypoints, want.keypoints)
    with pytest.raises(ValueError, match="C-contiguous"):
        m(pose, betas, trans, vertices_out=buf[:B, ::2])
