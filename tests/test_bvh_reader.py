"""BVH reading: forward kinematics against the test's own parser, the T-pose frame, and bad files."""
import numpy as np
import pytest
from bvh_tools import CMU_CLIP, reference_fk, smpl_motion, tpose_frames, tpose_rig, write_bvh
from scipy.spatial.transform import Rotation

from synth.motion.bvh.kinematics import forward_kinematics
from synth.motion.bvh.load import first_motion_frame, load_bvh_smpl
from synth.motion.bvh.reader import BvhError, read_bvh
from synth.motion.bvh.retarget import open_rest_joints

Z_UP = Rotation.from_euler("x", 90, degrees=True).as_matrix()


@pytest.fixture(scope="module")
def rest():
    return open_rest_joints()


def _rig_file(path, rest, newline="\n", **kw):
    local, trans = smpl_motion(40, seed=3)
    rig = tpose_rig(rest, 0.01, seed=5, six_channel=("L_knee", "spine2", "R_wrist"), world=Z_UP)
    rot, root = tpose_frames(local, trans, rest, 0.01, Z_UP)
    return write_bvh(path, rig, rot, root, newline=newline, **kw), rig


@pytest.mark.filterwarnings("ignore:Gimbal lock")
@pytest.mark.parametrize("newline", ["\n", "\r\n"])
def test_forward_kinematics_matches_an_independent_parser(tmp_path, rest, newline):
    # random channel orders per joint, 6-channel joints with zero OFFSETs, position channels Z X Y, CRLF
    path, rig = _rig_file(tmp_path / "rig.bvh", rest, newline)
    b = read_bvh(path)
    names, ref = reference_fk(path)
    assert b.names == names and sorted(names) == sorted(rig.names)
    assert b.num_frames == 40 and b.fps == pytest.approx(30.0, rel=1e-5) and len(b.end_parents) == 5
    assert [len(c) for c in b.channels] == [6 if rig.positions[rig.names.index(n)] else 3 for n in names]
    pos, glob = forward_kinematics(b)
    np.testing.assert_allclose(pos, ref, atol=1e-6)
    assert np.allclose(np.linalg.det(glob), 1.0)


def test_cmu_clip_fk_and_tpose_frame():
    b = read_bvh(CMU_CLIP)
    assert len(b.names) == 31 and b.channels[0] == ("Xposition", "Yposition", "Zposition", "Zrotation",
                                                    "Yrotation", "Xrotation")
    assert b.num_frames == 241 and len(b.end_parents) == 7
    _, ref = reference_fk(CMU_CLIP)
    np.testing.assert_allclose(forward_kinematics(b)[0], ref, atol=1e-9)
    assert first_motion_frame(b) == 1
    m = load_bvh_smpl(CMU_CLIP)
    assert m.skeleton == "cmu-mb" and len(m.pose) == 240 and m.frame_index[0] == 1 and m.frame_index[-1] == 240
    assert m.fps == pytest.approx(120.0, rel=1e-4) and m.pose.dtype == np.float32 and m.trans.shape == (240, 3)


@pytest.mark.filterwarnings("ignore:Gimbal lock")
def test_tpose_frame_dropped_only_when_it_is_one(tmp_path, rest):
    local, trans = smpl_motion(20, seed=1)
    rig = tpose_rig(rest, 0.01, seed=2)
    rig.positions = [j == 0 for j in range(24)]
    rot, root = tpose_frames(local, trans, rest, 0.01)
    with_t = write_bvh(tmp_path / "t.bvh", rig, rot, root, tpose_frame=True)
    m = load_bvh_smpl(with_t, _map(tmp_path, rig))
    assert len(m.pose) == 20 and list(m.frame_index[:2]) == [1, 2]
    # blank frames after it (every channel 0: no data yet) are not motion either
    lines = open(with_t).read().split("\n")
    k = lines.index("MOTION") + 3
    width = len(lines[k].split())
    lines[k + 1:k + 1] = [" ".join(["0"] * width)] * 3
    lines[k - 2] = "Frames: 24"
    blank = tmp_path / "blank.bvh"
    blank.write_text("\n".join(lines))
    m = load_bvh_smpl(blank, _map(tmp_path, rig))
    assert len(m.pose) == 20 and m.frame_index[0] == 4
    # a take that starts at rest is motion: frame 0 all zero, but frame 1 is as round
    rot[:2] = np.eye(3)
    still = write_bvh(tmp_path / "still.bvh", rig, rot, root)
    assert first_motion_frame(read_bvh(still)) == 0
    assert load_bvh_smpl(still, _map(tmp_path, rig)).frame_index[0] == 0


def _map(tmp_path, rig):
    from bvh_tools import RIG_NAMES, yaml_map
    return yaml_map(tmp_path / "map.yaml", RIG_NAMES, units=0.01)


GOOD = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Chest
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.033333
1 2 3 10 20 30 4 5 6
1 2 3 10 20 30 4 5 6
"""


@pytest.mark.parametrize("text, line, words", [
    ("", 1, "empty file"),
    (GOOD[:GOOD.index("  JOINT Chest") + 40], 8, "file ends inside the hierarchy"),    # truncated in the hierarchy
    (GOOD[:GOOD.index("MOTION")], 15, "expected 'MOTION'"),                           # hierarchy only
    (GOOD[:-8], 20, "frame 1 has 6 values, the hierarchy's channels need 9 (truncated?)"),  # last line cut
    (GOOD.replace("30 4 5 6\n1", "30 4 5\n1", 1), 19, "frame 0 has 8 values, the hierarchy's channels need 9"),
    (GOOD.replace("10 20 30 4 5 6\n", "10 2O 30 4 5 6\n", 1), 19, "expected a number, found '2O'"),
    (GOOD.replace("4 5 6\n1", "nan 5 6\n1", 1), 19, "frame 0 contains NaN"),
    (GOOD.replace("Frames: 2", "Frames: 0"), 17, "no frames"),
    (GOOD.replace("Frames: 2", "Frames: 3"), 20, "file ends after 2 of 3 frames"),
    (GOOD.replace("Frames: 2", "Frames: 1"), 20, "more frame lines than 'Frames: 1'"),
    (GOOD.replace("Xrotation Yrotation\n    End", "Xrotation Wrotation\n    End"), 9, "'Wrotation'"),
    (GOOD.replace("CHANNELS 3 Z", "CHANNELS 2 Z"), 9, "the count says 2 but the line lists 3 names"),
    (GOOD.replace("OFFSET 0 10 0", "OFFSET 0 ten 0"), 8, "OFFSET of 'Chest': expected a number, found 'ten'"),
    (GOOD.replace("Frame Time: 0.033333", "Frame Time: 0"), 18, "Frame Time must be a positive"),
    (GOOD.replace("ROOT Hips", "ROOT"), 2, "joint without a name"),
    (GOOD.replace("JOINT Chest", "JOINT Hips"), 6, "joint name 'Hips' appears twice"),
])
def test_bad_files_name_the_file_and_line(tmp_path, text, line, words):
    p = tmp_path / "bad.bvh"
    p.write_text(text)
    with pytest.raises(BvhError) as e:
        read_bvh(p)
    msg = str(e.value)
    assert msg.startswith(f"{p}: line {line}: ") and words in msg, msg


def test_good_file_reads(tmp_path):
    p = tmp_path / "good.bvh"
    p.write_text(GOOD)
    b = read_bvh(p)
    assert b.names == ["Hips", "Chest"] and b.motion.shape == (2, 9) and b.end_offsets.tolist() == [[0, 5, 0]]
    pos, glob = forward_kinematics(b)
    R = Rotation.from_euler("ZXY", [10, 20, 30], degrees=True).as_matrix()
    np.testing.assert_allclose(glob[0, 0], R, atol=1e-12)
    np.testing.assert_allclose(pos[0, 1], np.array([1, 2, 3]) + R @ [0, 10, 0], atol=1e-12)
