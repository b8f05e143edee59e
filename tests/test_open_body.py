"""Checks on the shipped open body model (smpl_layer/data/open_body_*.npz).

All but the last test need only numpy/scipy (+ smplx/torch for the smplx
equivalence); the regeneration test needs the ``build-model`` extra (anny).
"""
import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from smpl_layer import BodyModel
from tools.open_body import geometry
from tools.open_body.skeleton import SMPL_JOINT_NAMES, SMPL_PARENTS

DATA = Path(__file__).resolve().parents[1] / "smpl_layer" / "data"
GENDERS = ("neutral", "male", "female")
NAMES = {"neutral": "open", "male": "open-male", "female": "open-female"}
NUM_VERTICES = 13348


def npz_path(gender):
    return DATA / f"open_body_{gender}.npz"


@pytest.fixture(scope="module", params=GENDERS)
def gender(request):
    return request.param


@pytest.fixture(scope="module")
def models():
    return {g: BodyModel.load(NAMES[g]) for g in GENDERS}


@pytest.fixture(scope="module")
def model(models, gender):
    return models[gender]


@pytest.fixture(scope="module")
def raw(gender):
    with np.load(npz_path(gender)) as z:
        return {k: z[k] for k in z.files}


def joint(name):
    return SMPL_JOINT_NAMES.index(name)


def make_pose(**rotations):
    """(72,) axis-angle pose from joint name -> (3,) rotation."""
    p = np.zeros((24, 3), np.float32)
    for name, aa in rotations.items():
        p[joint(name)] = aa
    return p.reshape(-1)


# Ordinary poses (SMPL axes: x left, y up, z front; knee flexion is +x).
POSES = {
    "rest": make_pose(),
    "arms_down": make_pose(L_shoulder=(0, 0, -1.3), R_shoulder=(0, 0, 1.3)),
    "sitting": make_pose(L_hip=(-1.57, 0, 0), R_hip=(-1.57, 0, 0), L_knee=(1.57, 0, 0), R_knee=(1.57, 0, 0),
                         L_shoulder=(0, 0, -1.2), R_shoulder=(0, 0, 1.2)),
    "knee_bend": make_pose(L_knee=(1.57, 0, 0), R_knee=(1.2, 0, 0)),
    "hip_bend": make_pose(L_hip=(-1.2, 0, 0), R_hip=(0.4, 0, 0)),
    "hip_abduction": make_pose(L_hip=(0, 0, 0.6), R_hip=(0, 0, -0.6)),
    "elbows_bent": make_pose(L_elbow=(0, -1.5, 0), R_elbow=(0, 1.5, 0), L_shoulder=(0, 0, -0.6),
                             R_shoulder=(0, 0, 0.6)),
    "bend_forward": make_pose(spine1=(0.3, 0, 0), spine2=(0.3, 0, 0), spine3=(0.3, 0, 0), neck=(0.2, 0, 0),
                              head=(0.2, 0, 0)),
}
# betas 0 and +-2 along the first three shape directions
BETAS = np.array([np.zeros(10)] + [s * 2.0 * np.eye(10)[k] for k in range(3) for s in (1, -1)], np.float32)


# ---- files and loader ---------------------------------------------------------------------------

def test_loads_through_the_loader(model, gender):
    assert model.model_type == "smpl"
    assert model.num_joints == 24 and model.num_betas == 10 and model.num_vertices == NUM_VERTICES
    assert model.posedirs is None
    assert model.joint_names == list(SMPL_JOINT_NAMES)
    np.testing.assert_array_equal(model.parents, SMPL_PARENTS)
    assert model.metadata["gender"] == gender
    assert Path(model.path).name == f"open_body_{gender}.npz"
    for name in ("v_template", "shapedirs", "J_regressor", "weights"):
        assert getattr(model, name).dtype == np.float32
    assert model.faces.shape == (26692, 3) and model.faces.dtype == np.int64
    assert sorted(model.keypoint_sets) == ["coco17", "feet6", "smpl24"]


def test_file_layout(raw):
    V = NUM_VERTICES
    shapes = {"v_template": (V, 3), "shapedirs": (V, 3, 10), "J_regressor": (24, V), "weights": (V, 24),
              "kintree_table": (2, 24), "f": (26692, 3), "kp_coco17": (17, V), "kp_feet6": (6, V),
              "kp_coco17_names": (17,), "kp_feet6_names": (6,), "metadata": ()}
    assert set(raw) == set(shapes), "posedirs is omitted on purpose; no other keys"
    for key, shape in shapes.items():
        assert raw[key].shape == shape, key
    for key in ("v_template", "shapedirs", "J_regressor", "weights", "kp_coco17", "kp_feet6"):
        assert raw[key].dtype == np.float32, key
    assert raw["f"].dtype == np.int32
    np.testing.assert_array_equal(raw["kintree_table"][0], SMPL_PARENTS)
    assert npz_path("neutral").stat().st_size < 4e6


def test_watertight_mesh(model):
    trimesh = pytest.importorskip("trimesh")
    mesh = trimesh.Trimesh(model.v_template, model.faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume > 0  # outward normals


def test_rows_sum_to_one(model):
    for name, R in [("weights", model.weights), ("J_regressor", model.J_regressor)] + \
                   [(k, model.keypoint_set(k).regressor) for k in ("coco17", "feet6")]:
        assert R.min() >= 0, name
        np.testing.assert_allclose(R.sum(1), 1.0, atol=1e-5, err_msg=name)


def test_regressors_are_local(model):
    J = model.J_regressor @ model.v_template
    for j in range(24):
        support = np.flatnonzero(model.J_regressor[j])
        assert 1 <= len(support) <= 60, SMPL_JOINT_NAMES[j]
        assert np.linalg.norm(model.v_template[support] - J[j], axis=1).max() < 0.25, SMPL_JOINT_NAMES[j]


# ---- conventions ----------------------------------------------------------------------------------

@pytest.mark.parametrize("betas", [BETAS[0], BETAS[1], BETAS[2]], ids=["0", "+2", "-2"])
def test_rest_pose_is_a_t_pose(model, betas):
    J = model.rest_joints(betas[None])[0]
    for side, chain, axis in (("L", (16, 18, 20), (1, 0, 0)), ("R", (17, 19, 21), (-1, 0, 0))):
        elev = geometry.segment_elevations_deg(J, chain)
        dev = geometry.segment_deviation_deg(J, chain, np.array(axis, float))
        assert np.abs(elev).max() < 2.0, (side, elev)  # shoulder->elbow->wrist horizontal
        assert dev.max() < 2.0, (side, dev)  # ... and along +-x


def test_frame_conventions(model):
    J = model.rest_joints(np.zeros((1, 10)))[0]
    assert np.linalg.norm(J[0]) < 0.01  # pelvis at the origin
    for j, name in enumerate(SMPL_JOINT_NAMES):  # left side at +x
        if name.startswith("L_"):
            assert J[j, 0] > 0.015 and J[joint("R_" + name[2:]), 0] < -0.015, name  # collars: 2 cm
    assert J[joint("head"), 1] > J[joint("neck"), 1] > J[0, 1] > J[joint("L_knee"), 1]  # head up (+y)
    kp = model.keypoints(np.zeros((1, 72), np.float32), keypoint_set="coco17")[0]
    names = model.keypoint_set("coco17").names
    assert kp[names.index("nose"), 2] > J[joint("head"), 2] + 0.05  # facing +z
    feet = model.keypoints(np.zeros((1, 72), np.float32), keypoint_set="feet6")[0]
    fn = model.keypoint_set("feet6").names
    assert feet[fn.index("L_big_toe"), 2] > feet[fn.index("L_heel"), 2] + 0.15  # toes forward
    assert abs(model.v_template[:, 1].min() - J[joint("L_ankle"), 1]) < 0.15  # feet below the ankles


def test_keypoint_names_and_sides(model):
    from smpl_layer import COCO17

    assert model.keypoint_set("coco17").names == COCO17
    assert model.keypoint_set("feet6").names == ["L_big_toe", "R_big_toe", "L_small_toe", "R_small_toe",
                                                 "L_heel", "R_heel"]
    kp = model.keypoint_set("coco17").regressor @ model.v_template
    for i, name in enumerate(COCO17):
        if name.startswith("L_"):
            assert kp[i, 0] > 0 > kp[COCO17.index("R_" + name[2:]), 0], name
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the loader's side check must not warn
        BodyModel.load(str(npz_path("neutral")))


# ---- joints inside the mesh ------------------------------------------------------------------

def test_winding_number_of_a_cube():
    v = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    w = geometry.winding_numbers(np.array([[0.5, 0.5, 0.5], [0.9, 0.1, 0.2], [1.5, 0.5, 0.5], [0.5, -0.1, 0.5]]),
                                 v, f)
    np.testing.assert_allclose(np.abs(w), [1, 1, 0, 0], atol=1e-9)


@pytest.mark.parametrize("pose_name", sorted(POSES))
def test_joints_inside_the_mesh(models, pose_name):
    model = models["neutral"]
    pose = np.tile(POSES[pose_name], (len(BETAS), 1))
    out = model(pose, BETAS)
    for b in range(len(BETAS)):
        w = geometry.winding_numbers(out.joints[b], out.vertices[b], model.faces)
        outside = [SMPL_JOINT_NAMES[j] for j in np.flatnonzero(w < 0.5)]
        assert not outside, f"betas {BETAS[b].tolist()}: {outside} outside the mesh"


@pytest.mark.parametrize("g", ["male", "female"])
def test_gendered_joints_inside_the_mesh(models, g):
    model = models[g]
    pose = np.stack([POSES["rest"], POSES["sitting"], POSES["elbows_bent"]])
    for betas in (BETAS[1], BETAS[2]):
        out = model(pose, np.tile(betas, (len(pose), 1)))
        for b in range(len(pose)):
            w = geometry.winding_numbers(out.joints[b], out.vertices[b], model.faces)
            assert w.min() > 0.5, (g, b, betas[:3])


# ---- smplx equivalence ----------------------------------------------------------------------

def test_same_vertices_as_smplx(model):
    torch = pytest.importorskip("torch")
    smplx = pytest.importorskip("smplx")
    from smplx.utils import Struct

    V = model.num_vertices
    struct = Struct(v_template=model.v_template, shapedirs=model.shapedirs, J_regressor=model.J_regressor,
                    weights=model.weights, kintree_table=np.stack([model.parents, np.arange(24)]),
                    f=model.faces, posedirs=np.zeros((V, 3, 207), np.float32))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = smplx.SMPL(model_path="", data_struct=struct, num_betas=10)
    rng = np.random.default_rng(0)
    pose = rng.normal(0, 0.4, (4, 72)).astype(np.float32)
    betas = rng.normal(0, 1, (4, 10)).astype(np.float32)
    trans = rng.normal(0, 0.5, (4, 3)).astype(np.float32)
    with torch.no_grad():
        r = ref(global_orient=torch.from_numpy(pose[:, :3]), body_pose=torch.from_numpy(pose[:, 3:]),
                betas=torch.from_numpy(betas), transl=torch.from_numpy(trans))
    out = model(pose, betas, trans)
    assert np.abs(out.vertices - r.vertices.numpy()).max() < 1e-5
    assert np.abs(out.joints - r.joints[:, :24].numpy()).max() < 1e-5


# ---- shape space ------------------------------------------------------------------------------

def sampled_heights(model, n=2000, seed=0, chunk=500):
    betas = np.random.default_rng(seed).standard_normal((n, 10)).astype(np.float32)
    y0, dy = model.v_template[:, 1], model.shapedirs[:, 1, :]
    out = []
    for i in range(0, n, chunk):
        y = y0[None] + betas[i:i + chunk] @ dy.T
        out.append(y.max(1) - y.min(1))
    return np.concatenate(out)


def test_sampled_betas_reproduce_the_prior_height_range(model):
    prior = model.metadata["measures"]["anthropometry"]["height_m"]["prior_draws"]
    h = sampled_heights(model)
    for q, tol in (("p5", 0.025), ("p50", 0.02), ("p95", 0.025), ("p1", 0.04), ("p99", 0.04)):
        assert abs(np.percentile(h, int(q[1:])) - prior[q]) < tol, (q, np.percentile(h, int(q[1:])), prior[q])
    assert abs(h.std() - prior["std"]) < 0.01


def test_gendered_heights(models):
    med = {g: models[g].metadata["measures"]["anthropometry"]["height_m"]["prior_draws"]["p50"] for g in GENDERS}
    assert med["female"] + 0.05 < med["neutral"] < med["male"] - 0.05
    for g in GENDERS:
        assert 1.5 < med[g] < 1.85


def test_beta0_is_height(model):
    assert model.metadata["measures"]["pca"]["beta_height_correlation"][0] > 0.9
    h = [np.ptp(model.v_template[:, 1] + s * model.shapedirs[:, 1, 0]) for s in (-1, 1)]
    assert h[1] > h[0] + 0.1


def test_metadata_record(model, raw):
    md = json.loads(str(raw["metadata"]))
    assert md == model.metadata
    assert md["source"]["package"] == "anny" and md["source"]["version"]
    assert "Apache-2.0" in md["licence"] and "CC0" in md["licence"]
    assert md["build"]["seed"] == 0 and md["build"]["num_draws"] >= 500
    m = md["measures"]
    assert m["pca"]["cumulative_variance_explained"][-1] > 0.998
    assert m["pca"]["reconstruction_holdout_mean_mm"] < 1.5
    assert m["J_regressor"]["holdout_mean_mm"] < 6.0
    assert m["keypoints"]["refit"] == ["left_eye", "right_eye"]
    assert (DATA / "LICENSE-open-body.txt").is_file()


# ---- regeneration (needs anny) ------------------------------------------------------------------

@pytest.fixture(scope="module")
def rebuilt(tmp_path_factory):
    pytest.importorskip("anny")
    import torch

    from tools import build_open_body

    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("open_body")
    assert build_open_body.main(["--out", str(out), "--num-draws", "40", "--num-holdout", "10",
                                 "--genders", "neutral"]) == 0
    with np.load(out / "open_body_neutral.npz") as z:
        return {k: z[k] for k in z.files}, BodyModel.load(str(out / "open_body_neutral.npz"))


def test_regenerated_small_variant_matches_the_recipe(rebuilt):
    import anny

    small, small_model = rebuilt
    with np.load(npz_path("neutral")) as z:
        shipped = {k: z[k] for k in z.files}
    s_md, md = json.loads(str(small["metadata"])), json.loads(str(shipped["metadata"]))
    assert set(small) == set(shipped)
    for k in set(shipped) - {"metadata"}:
        assert small[k].shape == shipped[k].shape and small[k].dtype == shipped[k].dtype, k
    assert s_md["recipe"] == md["recipe"]  # same recipe, only the draw count differs
    assert s_md["build"]["num_draws"] == 40
    if md["source"]["version"] != anny.__version__:
        pytest.skip(f"shipped model built with anny {md['source']['version']}, installed {anny.__version__}")
    # what does not depend on the draws is identical
    for k in ("f", "kintree_table", "kp_coco17_names", "kp_feet6_names", "kp_feet6"):
        np.testing.assert_array_equal(small[k], shipped[k], err_msg=k)
    np.testing.assert_allclose(small["weights"], shipped["weights"], atol=1e-6)
    carried = [i for i, n in enumerate(shipped["kp_coco17_names"]) if n not in ("L_eye", "R_eye")]
    np.testing.assert_array_equal(small["kp_coco17"][carried], shipped["kp_coco17"][carried])
    # what does is close: 40 draws estimate the same mean body and T-pose
    assert np.linalg.norm(small["v_template"] - shipped["v_template"], axis=1).mean() < 0.015
    J_small = small_model.rest_joints(np.zeros((1, 10)))[0]
    J_ship = small["J_regressor"].astype(np.float64) @ shipped["v_template"]
    assert np.linalg.norm(J_small - J_ship, axis=1).max() < 0.03
    for chain in ((16, 18, 20), (17, 19, 21)):
        assert np.abs(geometry.segment_elevations_deg(J_small, chain)).max() < 1.0
    assert s_md["measures"]["J_regressor"]["mean_mm"] < 8.0


def test_draws_are_reproducible():
    pytest.importorskip("anny")
    from tools.open_body import recipe

    source = recipe.load_source()
    prior = recipe.Recipe().prior("neutral")
    a = recipe.draw(source, 4, 7, prior, chunk=4)
    b = recipe.draw(source, 4, 7, prior, chunk=2)
    np.testing.assert_allclose(a.vertices, b.vertices, atol=1e-12)
    np.testing.assert_allclose(a.joints, b.joints, atol=1e-12)
