"""Retargeting BVH to SMPL-24: segment angles against the BVH's own forward kinematics (the test's
parser), exact recovery of an SMPL motion written as a rig, rigs with bones along x, units, axes,
the CMU releases' names, and skeleton maps."""
import numpy as np
import pytest
from bvh_tools import (
    CMU_CLIP,
    RIG_NAMES,
    SEGMENT_JOINTS,
    along_x_rig,
    reference_fk,
    segment_angles,
    smpl_motion,
    tpose_frames,
    tpose_rig,
    write_bvh,
    yaml_map,
)
from scipy.spatial.transform import Rotation

from smpl_layer import SMPL_JOINTS, BodyModel
from synth.motion.bvh import BvhError, load_bvh_smpl
from synth.motion.bvh.retarget import open_rest_joints
from synth.motion.bvh.skeletons import BUILTIN, CMU_UNIT

pytestmark = pytest.mark.filterwarnings("ignore:Gimbal lock")
Z_UP = Rotation.from_euler("x", 90, degrees=True).as_matrix()  # y-up world -> z-up world


@pytest.fixture(scope="module")
def body():
    return BodyModel.load("open")


@pytest.fixture(scope="module")
def rest():
    return open_rest_joints()


def _posed(body, m, rows=slice(None)):
    return body(m.pose[rows], None, m.trans[rows], return_vertices=False).joints.astype(np.float64)


def _agreement(smpl_joints, bvh_points):
    """{kind: |angle difference| (n,)} between two {SMPL name: (N, 3)} joint sets."""
    a, b = segment_angles(smpl_joints), segment_angles(bvh_points)
    return {k: np.abs(a[k] - b[k]) for k in a}


def _assert_agreement(err, median=6.0, p90=15.0):
    for k, e in err.items():
        assert np.median(e) < median and np.percentile(e, 90) < p90, (k, np.median(e), np.percentile(e, 90))


def _geodesic_deg(aa1, aa2):
    R1 = Rotation.from_rotvec(aa1.reshape(-1, 3))
    R2 = Rotation.from_rotvec(aa2.reshape(-1, 3))
    return np.degrees((R1.inv() * R2).magnitude()).reshape(aa1.shape[0], -1)


def test_smpl_motion_written_as_a_zup_cm_rig_comes_back_exactly(tmp_path, body, rest):
    """The SMPL skeleton as a rig (other names, random channel orders, 6-channel joints with zero
    OFFSETs, cm, z up): joints, pose and translation come back; units and axes are detected."""
    local, trans = smpl_motion(90, seed=7)
    rig = tpose_rig(rest, 0.01, seed=1, six_channel=("L_elbow", "spine3", "R_ankle"), world=Z_UP)
    path = write_bvh(tmp_path / "rig.bvh", rig, *tpose_frames(local, trans, rest, 0.01, Z_UP))
    m = load_bvh_smpl(path, yaml_map(tmp_path / "rig.yaml", RIG_NAMES))   # units, up and forward: auto
    assert (m.units, m.up, m.forward) == (0.01, "z", "-y") and m.skeleton == "test-rig"
    truth = Rotation.from_matrix(local.reshape(-1, 3, 3)).as_rotvec().reshape(90, 72)
    err = _geodesic_deg(m.pose.astype(np.float64), truth)
    assert err.max() < 0.05, (SMPL_JOINTS[int(err.max(0).argmax())], err.max())
    np.testing.assert_allclose(m.trans, trans, atol=1e-5)
    names, ref = reference_fk(path)  # the file's own joints (metres, back to y up) against the posed body
    want = ref[:, [names.index(RIG_NAMES[s]) for s in SMPL_JOINTS]] @ Z_UP * 0.01
    got = _posed(body, m)
    np.testing.assert_allclose(got, want, atol=1e-4)


def test_rig_with_bones_along_x_and_no_upright_rest_pose(tmp_path, body, rest):
    """Every bone along its joint's local x (the zero-rotation pose is a line), branches through
    zero-length sockets, a random twist in every joint orient: segment angles follow the file's
    own forward kinematics, and knees and elbows come back as the written hinges."""
    local, trans = smpl_motion(120, seed=11)
    rig, loc, root = along_x_rig(rest, 0.01, local, trans, seed=4)
    path = write_bvh(tmp_path / "x.bvh", rig, loc, root)
    m = load_bvh_smpl(path, yaml_map(tmp_path / "x.yaml", RIG_NAMES, units="auto", up="y", forward="z"))
    assert m.units == 0.01
    names, ref = reference_fk(path)
    bvh = {s: ref[:, names.index(RIG_NAMES[s])] * 0.01 for s in SEGMENT_JOINTS}
    got = _posed(body, m)
    err = _agreement({s: got[:, SMPL_JOINTS.index(s)] for s in SEGMENT_JOINTS}, bvh)
    _assert_agreement(err)
    for k in ("knee", "elbow", "thighs", "upper_arms"):  # limb segments are laid exactly along the rig's
        assert err[k].max() < 0.1, (k, err[k].max())
    # the pose itself: positions fix the pelvis and the limb directions, the hinges fix the limbs'
    # twist, and a rest pose that says nothing about twist leaves each other joint's mean twist at zero
    truth = Rotation.from_matrix(local.reshape(-1, 3, 3)).as_rotvec().reshape(120, 72)
    err = np.median(_geodesic_deg(m.pose.astype(np.float64), truth), axis=0)
    assert err.max() < 5.0, dict(zip(SMPL_JOINTS, err.round(1)))
    assert err[[0, 1, 2, 4, 5, 18, 19]].max() < 0.5, err[[0, 1, 2, 4, 5, 18, 19]]


def test_cmu_clip_segment_angles_against_its_own_forward_kinematics(body):
    m = load_bvh_smpl(CMU_CLIP)
    assert m.skeleton == "cmu-mb" and m.units == CMU_UNIT and (m.up, m.forward) == ("y", "z")
    names, ref = reference_fk(CMU_CLIP)
    jm = BUILTIN["cmu-mb"].joints
    bvh = {s: ref[m.frame_index][:, names.index(jm[s])] for s in SEGMENT_JOINTS}
    got = _posed(body, m)
    err = _agreement({s: got[:, SMPL_JOINTS.index(s)] for s in SEGMENT_JOINTS}, bvh)
    _assert_agreement(err)
    # the body walks upright: the pelvis' up axis stays near world up
    up = Rotation.from_rotvec(m.pose[:, :3]).as_matrix()[:, :, 1]
    assert (up[:, 1] > 0.85).all()
    # CMU elbows are hinges: after the hinge twist they bend about SMPL's elbow axis (y)
    for j in (18, 19):
        aa = m.pose[:, 3 * j:3 * j + 3].astype(np.float64)
        bent = np.linalg.norm(aa, axis=1) > np.radians(20)
        axis = aa[bent] / np.linalg.norm(aa[bent], axis=1, keepdims=True)
        assert bent.sum() > 50 and np.median(np.abs(axis[:, 1])) > np.cos(np.radians(3))


RENAMES = {
    "cmu-3dsmax": {"LeftUpLeg": "LeftHip", "LeftLeg": "LeftKnee", "LeftFoot": "LeftAnkle", "LeftToeBase": "LeftToe",
                   "Spine": "Chest", "Spine1": "Chest2", "LowerBack": "lowerback", "Neck": "lowerneck",
                   "Neck1": "Neck", "LeftShoulder": "LeftCollar", "LeftArm": "LeftShoulder",
                   "LeftForeArm": "LeftElbow", "LeftHand": "LeftWrist", "LeftFingerBase": "lhand",
                   "LeftHandIndex1": "LFingers"},
    "cmu-daz": {"Hips": "hip", "Spine": "abdomen", "Spine1": "chest", "Neck1": "neck", "Head": "head",
                "LeftShoulder": "lCollar", "LeftArm": "lShldr", "LeftForeArm": "lForeArm", "LeftHand": "lHand",
                "LHipJoint": "lButtock", "LeftUpLeg": "lThigh", "LeftLeg": "lShin", "LeftFoot": "lFoot"},
}


def _renamed(text, renames):
    import re
    mirror = {}
    for a, b in renames.items():
        mirror[a] = b
        ra = a.replace("Left", "Right").replace("LHip", "RHip")
        rb = b.replace("Left", "Right").replace("lhand", "rhand").replace("LFingers", "RFingers")
        rb = "r" + rb[1:] if b[0] == "l" and b[1].isupper() else rb
        mirror[ra] = rb
    return re.sub(r"(?<=JOINT )(\S+)|(?<=ROOT )(\S+)", lambda mt: mirror.get(mt.group(0), mt.group(0)), text)


@pytest.mark.parametrize("release", ["cmu-3dsmax", "cmu-daz"])
def test_other_cmu_releases_detected_from_the_names(tmp_path, body, release):
    path = tmp_path / f"{release}.bvh"
    path.write_text(_renamed(open(CMU_CLIP).read(), RENAMES[release]))
    m = load_bvh_smpl(path)  # auto: their own maps; units and axes detected
    assert m.skeleton == release and m.units == CMU_UNIT and (m.up, m.forward) == ("y", "z")
    names, ref = reference_fk(path)
    jm = BUILTIN[release].joints
    bvh = {s: ref[m.frame_index][:, names.index(jm[s])] for s in SEGMENT_JOINTS}
    got = _posed(body, m)
    _assert_agreement(_agreement({s: got[:, SMPL_JOINTS.index(s)] for s in SEGMENT_JOINTS}, bvh))
    mb = load_bvh_smpl(CMU_CLIP)
    np.testing.assert_allclose(m.trans, mb.trans, atol=1e-6)
    same = [SMPL_JOINTS.index(s) for s in SEGMENT_JOINTS]  # the joints both maps drive alike
    np.testing.assert_allclose(got[:, same], _posed(body, mb)[:, same], atol=1e-4)


def test_unmapped_joints_follow_their_parent(tmp_path, rest):
    local, trans = smpl_motion(30, seed=2)
    rig = tpose_rig(rest, 0.01, seed=3)
    path = write_bvh(tmp_path / "rig.bvh", rig, *tpose_frames(local, trans, rest, 0.01))
    m = load_bvh_smpl(path, yaml_map(tmp_path / "m.yaml", RIG_NAMES, 0.01, "y", "z",
                                     leave_out=("spine2", "L_wrist", "L_hand", "head")))
    p = m.pose.reshape(-1, 24, 3)
    for s in ("spine2", "L_wrist", "L_hand", "head"):
        assert np.abs(p[:, SMPL_JOINTS.index(s)]).max() < 1e-6, s
    # spine1 then points at spine3 through the rigid spine2: the chest lies in the rig's direction
    # (a rigid spine2 keeps its rest length, so it sits a few mm off where the rig bends there)
    body = BodyModel.load("open")
    names, ref = reference_fk(path)
    got = _posed(body, m)
    want = ref[:, names.index(RIG_NAMES["spine3"])] - ref[:, names.index(RIG_NAMES["spine1"])]
    cos = np.sum(normalize(got[:, 9] - got[:, 3]) * normalize(want), axis=1)
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 0.01
    np.testing.assert_allclose(got[:, 9], ref[:, names.index(RIG_NAMES["spine3"])] * 0.01, atol=5e-3)


def normalize(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _write_map(tmp_path, text):
    p = tmp_path / "map.yaml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("text, words", [
    ("name: x\njoints:\n  pelvis: Hips\nscale: 2\n", "unknown key 'scale'"),
    ("joints:\n  pelvis: Hips\n  L_elbo: LeftForeArm\n", "key 'joints.L_elbo': not an SMPL joint"),
    ("joints:\n  L_knee: LeftLeg\n", "'pelvis' must be mapped"),
    ("joints:\n  pelvis: Hips\nunits: -1\n", "key 'units'"),
    ("joints:\n  pelvis: Hips\nup: w\n", "key 'up': expected one of x, y, z"),
    ("joints: [Hips]\n", "key 'joints': expected a mapping"),
    ("joints:\n  pelvis: Hips\n  L_hip: Hips\n", "puts two SMPL joints on 'Hips'"),
    ("joints:\n  pelvis: Hips\n  L_knee: Nowhere\n", "names joints the file lacks: L_knee -> Nowhere"),
    ("joints:\n  pelvis: LeftLeg\n  L_knee: Hips\n", "which is not below 'LeftLeg'"),
])
def test_bad_skeleton_maps_name_the_file_and_key(tmp_path, text, words):
    p = _write_map(tmp_path, text)
    with pytest.raises(BvhError) as e:
        load_bvh_smpl(CMU_CLIP, str(p))
    assert words in str(e.value) and (str(p) in str(e.value) or CMU_CLIP in str(e.value)), str(e.value)


def test_unknown_rig_without_a_map(tmp_path, rest):
    local, trans = smpl_motion(5)
    rig = tpose_rig(rest, 0.01)
    path = write_bvh(tmp_path / "rig.bvh", rig, *tpose_frames(local, trans, rest, 0.01))
    with pytest.raises(BvhError, match="match no built-in skeleton map"):
        load_bvh_smpl(path)
    with pytest.raises(BvhError, match="cmu-mb"):
        load_bvh_smpl(path, "cmu-mb")
