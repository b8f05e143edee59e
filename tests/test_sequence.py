"""Sequences: frames and tracks of a video's keypoint files, smoothing, and motion files that read back.

The round trips write a track's motion as AMASS npz and BVH, read them back through the
real ``generate`` CLI (a subprocess) with no random rotation, jitter or noise, and
compare the shards' joints with the body layer's joints for the motion written:
the generator's canonical orientation (heading removed, ``synth.geometry.canonical_transform``)
is applied to the expected joints too, so the comparison is exact in every frame
(no per-frame alignment hides an error).
"""
import glob
import json
import sys
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np
import pytest

from smpl_layer import BodyModel
from smpl_layer.rotations import axis_angle_to_matrix, euler_to_matrix, matrix_to_euler_zyx
from synth.geometry import CANONICAL, canonical_transform
from synth.motion.bvh.reader import read_bvh
from synth.motion.bvh.skeletons import detect
from train.data.keypoint_files import KeypointFileError, read_keypoint_file, select_persons
from train.predict.motion_export import amass_arrays, write_amass, write_bvh
from train.predict.sequence import sequence_frames
from train.predict.smoothing import OneEuroConfig, one_euro, smooth_rotations
from train.predict.track_motion import TrackConfig, fill_gaps, pelvis_in_camera, track_motions
from train.predict.tracking import TrackerConfig, box_iou, link_by_overlap, tracks_from_ids

sys.path.insert(0, str(Path(__file__).parent))
from sequence_helpers import (
    FRAMES,
    MISSING,
    camera_pose,
    cmu_clip,
    make_video,
    write_coco_results,
    write_openpose_folder,  # noqa: E402
)
from synth_helpers import cli, scratch  # noqa: E402,F401


@pytest.fixture(scope="module")
def video():
    return make_video()


@pytest.fixture(scope="module")
def body():
    return BodyModel.load("open")


def _same_partition(track, person):
    """Tracks equal the persons up to renumbering."""
    pairs = set(zip(track.tolist(), person.tolist()))
    return len(pairs) == len(set(track.tolist())) == len(set(person.tolist()))


def _persons_of_rows(video, persons, frame):
    """The true person of every row: the one whose keypoints those are."""
    out = []
    for r in range(len(persons)):
        d = [np.abs(video.keypoints[p, frame[r]] - persons.keypoints[r]).max() for p in range(2)]
        out.append(int(np.argmin(d)))
    return np.asarray(out)


# ---- frames and tracks -------------------------------------------------------------------------
@pytest.mark.parametrize("names", [False, True])
def test_crossing_persons_are_tracked_by_overlap(video, scratch, names):  # noqa: F811
    path = write_coco_results(video, scratch / f"crossing_{names}.json", names=names)
    persons = read_keypoint_file(path)
    frames = sequence_frames(path, persons)
    assert frames.track is None and frames.num_frames == FRAMES
    sel = select_persons(persons)
    assert len(sel.index) == len(persons) == 2 * FRAMES - 1
    truth = _persons_of_rows(video, persons, frames.frame)
    # the boxes overlap while the persons cross: a tracker that matched by position alone would swap them
    b = sel.bbox
    crossing = [t for t in range(FRAMES) if (frames.frame == t).sum() == 2
                and box_iou(b[frames.frame == t][:1], b[frames.frame == t][1:])[0, 0] > 0.1]
    assert len(crossing) >= 3
    track = link_by_overlap(frames.frame, b, TrackerConfig(iou_threshold=0.3, max_gap=3))
    assert _same_partition(track, truth) and len(set(track.tolist())) == 2
    # a gap of one frame needs max_gap >= 2: with 1 the missing person comes back as a new track
    assert len(set(link_by_overlap(frames.frame, b, TrackerConfig(0.3, 1)).tolist())) == 3


def test_given_track_ids_are_the_tracks(video, scratch):  # noqa: F811
    path = write_coco_results(video, scratch / "tracked.json", track_ids=["walker", 7])
    persons = read_keypoint_file(path)
    frames = sequence_frames(path, persons)
    truth = _persons_of_rows(video, persons, frames.frame)
    assert [{"walker": 0, 7: 1}[t] for t in frames.track] == truth.tolist()
    assert _same_partition(tracks_from_ids(frames.frame, frames.track), truth)
    with pytest.raises(ValueError, match="twice in frame"):
        tracks_from_ids(np.zeros(2, np.int64), ["a", "a"])


def test_track_ids_on_some_entries_only_fail_naming_the_entry(video, scratch):  # noqa: F811
    path = write_coco_results(video, scratch / "half.json", track_ids=[1, 2])
    data = json.loads(path.read_text())
    del data[3]["track_id"]
    path.write_text(json.dumps(data))
    with pytest.raises(KeypointFileError, match=r"\[3\]\.track_id: missing"):
        sequence_frames(path, read_keypoint_file(path))
    for e in data:  # both persons of one frame on one track
        e["track_id"] = 1 if e["image_id"] == data[2]["image_id"] else e.get("track_id", 2)
    assert sum(e["image_id"] == data[2]["image_id"] for e in data) == 2
    path.write_text(json.dumps(data))
    r = cli("predict", "default", "--keypoints", path, "--sequence", "--out", path.parent / "dup")
    assert r.returncode == 2 and "Traceback" not in r.stderr and "a track has one person per frame" in r.stderr


def test_openpose_folder_frames_follow_file_names(video, scratch):  # noqa: F811
    folder = write_openpose_folder(video, scratch / "openpose_seq")
    persons = read_keypoint_file(folder)
    frames = sequence_frames(folder, persons)
    assert frames.num_frames == FRAMES
    assert frames.labels[5] == "clip_000000000005"
    assert np.bincount(frames.frame, minlength=FRAMES)[MISSING[1]] == 1
    truth = _persons_of_rows(video, persons, frames.frame)
    sel = select_persons(persons)
    assert _same_partition(link_by_overlap(frames.frame, sel.bbox, TrackerConfig(0.3, 3)), truth)


def test_number_ids_keep_missing_frames(video, scratch):  # noqa: F811
    path = write_coco_results(video, scratch / "gap.json")
    data = [e for e in json.loads(path.read_text()) if e["image_id"] != 103]  # frame 3 empty
    path.write_text(json.dumps(data))
    frames = sequence_frames(path, read_keypoint_file(path))
    assert frames.num_frames == FRAMES and 3 not in frames.frame.tolist()


# ---- smoothing ---------------------------------------------------------------------------------
def _lag(clean, other, max_lag=8):
    """Integer shift (frames) maximising the cross-correlation: > 0 when ``other`` is late."""
    a, b = (clean - clean.mean()).ravel(), (other - other.mean()).ravel()
    cc = [np.dot(a[max_lag:-max_lag], b[max_lag + k:len(b) - max_lag + k]) for k in range(-max_lag, max_lag + 1)]
    return int(np.argmax(cc)) - max_lag


def test_one_euro_removes_jitter_with_a_small_lag():
    t = np.arange(300) / 30.0
    clean = 0.3 * np.sin(2 * np.pi * 0.5 * t)[:, None]  # a quaternion component's size and pace
    noisy = clean + np.random.default_rng(0).normal(0, 0.02, clean.shape)
    out = one_euro(noisy, 30.0, OneEuroConfig())
    jitter = lambda x: np.abs(np.diff(x - clean, 2, axis=0))[30:].mean()  # noqa: E731
    assert jitter(out) < 0.5 * jitter(noisy)
    assert _lag(clean[30:], out[30:]) in (0, 1, 2) and _lag(clean[30:], noisy[30:]) == 0
    slow = one_euro(noisy, 30.0, OneEuroConfig(0.2, 0.0))  # a plain low-pass at 0.2 Hz lags more
    assert _lag(clean[30:], slow[30:]) > _lag(clean[30:], out[30:])
    assert np.allclose(one_euro(np.full((50, 2), 3.0), 30.0), 3.0)


def test_rotation_smoothing_ignores_quaternion_sign_and_keeps_a_constant():
    a = np.pi - 1e-3
    aa = np.tile([[0.0, 0.0, a]], (40, 1))[:, None]
    aa[::2] = [0.0, 0.0, a - 2 * np.pi]  # the same rotation, its quaternion of the other sign
    R_in = axis_angle_to_matrix(aa)
    out = smooth_rotations(aa, 30.0)
    assert np.abs(axis_angle_to_matrix(out) - R_in[1]).max() < 1e-6


# ---- camera, gaps, euler angles ----------------------------------------------------------------
def test_pelvis_from_a_pinhole_projection():
    rng = np.random.default_rng(1)
    f, c = 1200.0, np.array([640.0, 360.0])
    p = np.stack([rng.uniform(-2, 2, 20), rng.uniform(-1, 1, 20), rng.uniform(3, 12, 20)], 1)
    S = f / p[:, 2]                       # pixels per metre at the pelvis' depth
    uv = f * p[:, :2] / p[:, 2:] + c      # the pelvis' image position
    cam = np.concatenate([S[:, None], uv / S[:, None]], 1)  # U = S (X + TX) at X = 0
    assert np.allclose(pelvis_in_camera(cam, f, c), p, atol=1e-9)


def test_gaps_are_filled_between_their_neighbours():
    pose = np.zeros((3, 72))
    pose[:, 5] = [0.0, 0.9, 1.0]  # a joint turning about z; frames 0, 3, 4
    full, observed, index, p, b, c = fill_gaps(np.array([0, 3, 4]), pose, np.ones((3, 10)), np.eye(3))
    assert full.tolist() == [0, 1, 2, 3, 4] and observed.tolist() == [True, False, False, True, True]
    assert index.tolist() == [0, -1, -1, 1, 2]
    assert np.allclose(p[[0, 3, 4]], pose) and 0 < p[1, 5] < p[2, 5] < 0.9
    assert abs(p[1, 5] - 0.3) < 0.01 and abs(p[2, 5] - 0.6) < 0.01  # nlerp: nearly uniform in angle
    assert np.allclose(c[1], [2 / 3, 1 / 3, 0])


def test_euler_zyx_round_trip_with_the_bvh_reader():
    rng = np.random.default_rng(2)
    R = axis_angle_to_matrix(rng.normal(0, 1.5, (500, 3)))
    R[0] = euler_to_matrix(np.radians([[30.0, 90.0, 10.0]]), "zyx")[0]  # gimbal lock
    back = euler_to_matrix(matrix_to_euler_zyx(R), "zyx")
    assert np.abs(back - R).max() < 1e-9


# ---- motion files that read back ---------------------------------------------------------------
def _predictions(pose_cam, betas, frames_n):
    """Predictions-like rows of one person: camera-frame poses, a moving box, a camera."""
    bbox = np.tile([100.0, 50.0, 200.0, 400.0], (frames_n, 1))
    bbox[:, 0] += 3 * np.arange(frames_n)
    cam = np.tile([0.8, 0.0, 0.1], (frames_n, 1))
    cam[:, 0] += 0.01 * np.arange(frames_n)
    return SimpleNamespace(pose=pose_cam.astype(np.float32), betas=betas.astype(np.float32),
                           bbox=bbox.astype(np.float32), camera=cam.astype(np.float32))


def _shard_joints(folder):
    J, F = [], []
    for f in sorted(glob.glob(str(Path(folder) / "*.h5"))):
        with h5py.File(f) as h:
            J.append(h["joints_3d"][:])
            F.append(h["frame_index"][:])
    return np.concatenate(J).astype(np.float64), np.concatenate(F)


def _expected(body, motion, betas):
    """Root-relative joints of the motion's pose (y-up world root) and betas, turned as the generator turns them."""
    T = len(motion.frames)
    j = body(motion.pose, np.tile(betas, (T, 1)), return_vertices=False).joints.astype(np.float64)
    j -= j[:, :1]
    G = canonical_transform(axis_angle_to_matrix(motion.pose[:, :3]))
    return np.einsum("tab,tjb->tja", G, j)


GENERATE = ("--quiet", "source.fps=30", "rotation.roll_deg=[0,0]", "rotation.pitch_deg=[0,0]", "rotation.yaw_deg=[0,0]",
            "jitter.shift_px=0", "jitter.scale=[1,1]")


@pytest.fixture(scope="module")
def written_track(scratch, body):  # noqa: F811
    T = 40
    pose_cam = camera_pose(cmu_clip(3, T, step=1))
    betas = np.tile(np.random.default_rng(5).normal(0, 1.0, 10), (T, 1))
    frame = np.arange(T)
    keep = frame != 17  # one frame missing: filled in
    preds = _predictions(pose_cam[keep], betas[keep], keep.sum())
    motions = track_motions(preds, frame[keep], np.zeros(keep.sum(), np.int64), ["track_00"], TrackConfig(fps=30))
    assert len(motions) == 1 and len(motions[0].frames) == T and motions[0].observed.sum() == T - 1
    tracks = scratch / "rt" / "tracks"
    m = motions[0]
    write_amass(tracks / "track_00_poses.npz", m, body.rest_pelvis())
    write_bvh(tracks / "track_00.bvh", m, body.rest_joints(m.shape[None])[0])
    return m, tracks, pose_cam


def test_amass_npz_layout(written_track, body):
    m, tracks, _ = written_track
    with np.load(tracks / "track_00_poses.npz") as z:
        assert z["poses"].shape == (40, 156) and z["trans"].shape == (40, 3) and z["betas"].shape == (10,)
        assert float(z["mocap_framerate"]) == 30.0 and str(z["gender"]) == "neutral"
        assert np.array_equal(z["poses"][:, 3:66], m.pose[:, 3:66])
        assert np.array_equal(z["poses"][:, 66:69], m.pose[:, 66:69])      # SMPL L_hand -> SMPL-H 22
        assert np.array_equal(z["poses"][:, 111:114], m.pose[:, 69:72])    # SMPL R_hand -> SMPL-H 37
        assert not z["poses"][:, 69:111].any() and not z["poses"][:, 114:].any()
        # z-up: a person upright in the camera stands along +z
        up = axis_angle_to_matrix(z["poses"][:, :3])[:, :, 1]
        assert (up[:, 2] > 0.8).all()
        # the pelvis in the z-up world is J0 + trans
        a = amass_arrays(m, body.rest_pelvis())
        assert np.allclose(a["trans"] + body.rest_pelvis()(m.shape), m.pelvis @ np.array(
            [[1, 0, 0], [0, 0, -1], [0, 1, 0]]).T)


def test_amass_round_trip_through_generate(written_track, body, scratch):  # noqa: F811
    m, tracks, _ = written_track
    out = scratch / "rt" / "gen_amass"
    r = cli("generate", "--source", "amass", "--amass-root", tracks, "--out", out, *GENERATE, "body.betas=keep")
    assert r.returncode == 0, r.stderr
    J, F = _shard_joints(out)
    assert sorted(F.tolist()) == list(range(40))
    err = np.linalg.norm(J - _expected(body, m, m.shape)[F], axis=-1)
    assert err.max() < 1e-4  # float32 shards: exact


def test_bvh_round_trip_through_generate(written_track, body, scratch):  # noqa: F811
    m, tracks, _ = written_track
    bvh = read_bvh(tracks / "track_00.bvh")
    assert detect(str(tracks / "track_00.bvh"), bvh.names).name == "smpl"
    out = scratch / "rt" / "gen_bvh"
    # BVH carries no shape: generate the mean body, whose joints are the motion's pose on betas 0
    r = cli("generate", "--source", "bvh", "--bvh-root", tracks, "--out", out, *GENERATE,
            "source.bvh_skeleton=auto", "body.betas=sample", "body.betas_std=0")
    assert r.returncode == 0, r.stderr
    J, F = _shard_joints(out)
    assert sorted(F.tolist()) == list(range(40))
    err = np.linalg.norm(J - _expected(body, m, np.zeros(10))[F], axis=-1)
    # the file's skeleton has the track's shape (betas ~ N(0, 1) here), the generator's body the mean one:
    # bone directions transfer, and where several bones leave one joint (hips, collars) the shapes differ
    assert err.mean() < 0.003 and err.max() < 0.010, (err.mean(), err.max())


def test_bvh_of_the_mean_shape_reads_back_exactly(scratch, body):  # noqa: F811
    T = 20
    pose_cam = camera_pose(cmu_clip(4, T, step=2))
    preds = _predictions(pose_cam, np.zeros((T, 10)), T)
    m = track_motions(preds, np.arange(T), np.zeros(T, np.int64), ["mean"], TrackConfig(fps=25))[0]
    tracks = scratch / "rt_mean"
    write_bvh(tracks / "mean.bvh", m, body.rest_joints(np.zeros((1, 10)))[0])
    out = scratch / "rt_mean_gen"
    r = cli("generate", "--source", "bvh", "--bvh-root", tracks, "--out", out, *GENERATE, "source.fps=25",
            "body.betas=sample", "body.betas_std=0")
    assert r.returncode == 0, r.stderr
    J, F = _shard_joints(out)
    assert np.linalg.norm(J - _expected(body, m, np.zeros(10))[F], axis=-1).max() < 1e-4
    # and the root's world orientation survived: the camera-frame pose turned by Rx(180)
    assert np.allclose(axis_angle_to_matrix(m.pose[:, :3]), CANONICAL @ axis_angle_to_matrix(pose_cam[:, :3]),
                       atol=1e-6)


# ---- predict --sequence, end to end ------------------------------------------------------------
def _true_person(video, frame, bbox):
    """The video's person whose keypoints' box is ``bbox`` (xywh) in ``frame``."""
    from train.data.crop import box_from_keypoints

    boxes = box_from_keypoints(video.keypoints[:, frame, :, :2], np.ones((2, 17), bool))
    return int(np.argmin(np.abs(boxes - bbox).max(1)))


@pytest.fixture(scope="module")
def predicted_sequence(video, scratch):  # noqa: F811
    folder = write_openpose_folder(video, scratch / "video_openpose")
    out = scratch / "video_pred"
    r = cli("predict", "default", "--keypoints", folder, "--sequence", "--export", "bvh", "--out", out,
            "--quiet")
    assert r.returncode == 0, r.stderr
    assert "tracks: 2 (track_00 16 frames, track_01 16 frames)" in r.stdout
    with np.load(out / "predictions.npz") as z:
        preds = {k: z[k] for k in z.files}
    return out, preds, json.loads((out / "tracks" / "tracks.json").read_text())


def test_predict_sequence_tracks_the_crossing_persons(video, predicted_sequence):
    out, preds, summary = predicted_sequence
    assert len(preds["person"]) == 2 * FRAMES - 1
    seen = set()
    for t in summary["tracks"]:
        rows = np.asarray(t["prediction_rows"])
        frames = np.arange(t["first_frame"], t["first_frame"] + t["num_frames"])
        who = {_true_person(video, f, preds["bbox"][r]) for f, r in zip(frames, rows) if r >= 0}
        assert len(who) == 1, t["track"]   # one person per track, through the crossing
        seen |= who
        missing = frames[rows < 0].tolist()
        assert missing == ([MISSING[1]] if who == {MISSING[0]} else [])
    assert seen == {0, 1}


def _expected_from_predictions(body, pose_cam, betas):
    """The generator's view of predicted camera-frame poses on ``betas``: root-relative, heading removed."""
    T = len(pose_cam)
    j = body(pose_cam, np.tile(betas, (T, 1)), return_vertices=False).joints.astype(np.float64)
    j -= j[:, :1]
    world_root = CANONICAL @ axis_angle_to_matrix(pose_cam[:, :3].astype(np.float64))
    G = canonical_transform(world_root) @ CANONICAL  # camera -> world -> the generator's canonical frame
    return np.einsum("tab,tjb->tja", G, j)


@pytest.mark.parametrize("kind", ["amass", "bvh"])
def test_predicted_tracks_read_back_through_generate(predicted_sequence, body, scratch, kind):  # noqa: F811
    out, preds, summary = predicted_sequence
    gen = scratch / f"video_gen_{kind}"
    if kind == "amass":
        args = ("--source", "amass", "--amass-root", out / "tracks", "--out", gen, *GENERATE, "body.betas=keep")
    else:
        args = ("--source", "bvh", "--bvh-root", out / "tracks", "--out", gen, *GENERATE, "source.bvh_skeleton=auto",
                "body.betas=sample", "body.betas_std=0")
    r = cli("generate", *args)
    assert r.returncode == 0, r.stderr
    J, F, S = [], [], []
    for f in sorted(glob.glob(str(gen / "*.h5"))):
        with h5py.File(f) as h:
            J.append(h["joints_3d"][:])
            F.append(h["frame_index"][:])
            S += [h["sources"].asstr()[i] for i in h["source_id"][:]]
    J, F, S = np.concatenate(J).astype(np.float64), np.concatenate(F), np.asarray(S)
    assert len(J) == sum(t["num_frames"] for t in summary["tracks"])
    errs = []
    for t in summary["tracks"]:
        rows = np.asarray(t["prediction_rows"])
        with np.load(out / "tracks" / f"{t['track']}_poses.npz") as z:
            shape = z["betas"]
        sel = S == (f"{t['track']}_poses.npz" if kind == "amass" else f"{t['track']}.bvh")
        assert sel.sum() == t["num_frames"]
        frames, got = F[sel], J[sel]
        obs = rows[frames] >= 0
        pose = preds["pose"][rows[frames][obs]]
        want = _expected_from_predictions(body, pose, shape if kind == "amass" else np.zeros(10))
        errs.append(np.linalg.norm(got[obs] - want, axis=-1))
    err = np.concatenate(errs)
    if kind == "amass":  # the same pose and shape: float error only
        assert err.max() < 2e-4, err.max()
    else:  # the mean body on the track's skeleton's limb directions (see the BVH round trip above)
        assert err.mean() < 0.004 and err.max() < 0.015, (err.mean(), err.max())


def test_predict_sequence_with_given_track_ids(video, scratch):  # noqa: F811
    path = write_coco_results(video, scratch / "video_tracked.json", track_ids=["walker", 7])
    out = scratch / "video_pred_ids"
    r = cli("predict", "default", "--keypoints", path, "--sequence", "--smooth", "--out", out, "--quiet")
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "tracks" / "tracks.json").read_text())
    assert summary["tracker"] == "given track ids" and summary["smoothing"]["beta"] == 4.0
    assert sorted(t["track"] for t in summary["tracks"]) == ["track_7", "track_walker"]
    with np.load(out / "predictions.npz") as z:
        bbox = z["bbox"]
    for t in summary["tracks"]:
        rows = np.asarray(t["prediction_rows"])
        frames = np.arange(t["first_frame"], t["first_frame"] + t["num_frames"])
        who = {_true_person(video, f, bbox[r]) for f, r in zip(frames, rows) if r >= 0}
        assert who == {0 if t["track"] == "track_walker" else 1}
        assert (out / "tracks" / f"{t['track']}_poses.npz").exists()
        assert not (out / "tracks" / f"{t['track']}.bvh").exists()


def test_sequence_flags_need_sequence(scratch, video):  # noqa: F811
    path = write_coco_results(video, scratch / "video_flags.json")
    r = cli("predict", "default", "--keypoints", path, "--smooth", "--out", scratch / "flags")
    assert r.returncode == 2 and "--smooth need --sequence" in r.stderr and "Traceback" not in r.stderr
    r = cli("predict", "default", "--keypoints", path, "--side-view", "--out", scratch / "flags")
    assert r.returncode == 2 and "--side-view need --overlays" in r.stderr and "Traceback" not in r.stderr


# ---- overlays a person can judge -----------------------------------------------------------------
def test_overlays_show_both_keypoint_sets_and_a_side_view(video, scratch):  # noqa: F811
    import cv2
    import trimesh

    from train.predict.overlay_drawing import INPUT_COLOR, MODEL_COLOR

    folder = write_openpose_folder(video, scratch / "video_overlay")
    images = scratch / "video_images"
    images.mkdir(exist_ok=True)
    H, W = 640, 600
    for t in range(FRAMES):
        cv2.imwrite(str(images / f"clip_{t:012d}.png"), np.full((H, W, 3), 90, np.uint8))
    out = scratch / "video_overlay_out"
    r = cli("predict", "default", "--keypoints", folder, "--images", images, "--overlays", "--side-view",
            "--meshes", "obj", "--up", "y", "--out", out, "--quiet")
    assert r.returncode == 0, r.stderr
    with np.load(out / "predictions.npz") as z:
        preds = {k: z[k] for k in z.files}
    # y-up meshes: the predictions' camera-frame vertices turned by 180 degrees about x
    m = trimesh.load(out / "meshes" / f"{preds['image_id'][0]}_{preds['person'][0]:02d}.obj", process=False)
    np.testing.assert_allclose(m.vertices, preds["vertices"][0] * [1, -1, -1], atol=1e-5)
    png = cv2.cvtColor(cv2.imread(str(out / "overlays" / "clip_000000000002.png")), cv2.COLOR_BGR2RGB)
    assert png.shape == (H, 2 * W, 3)  # the image and the side panel beside it
    rows = np.flatnonzero(preds["image_id"] == "clip_000000000002")

    def has_color(xy, color):
        x, y = int(round(xy[0])), int(round(xy[1]))
        patch = png[max(0, y - 3):y + 4, max(0, x - 3):x + 4].reshape(-1, 3).astype(int)
        return bool((np.abs(patch - color).max(1) < 40).any())

    for r_ in rows:
        p = _true_person(video, 2, preds["bbox"][r_])
        model = preds["keypoints_2d"][r_]
        # every input keypoint shows (drawn last); the model's crosses show around them
        assert all(has_color(xy, INPUT_COLOR) for xy in video.keypoints[p, 2, :, :2])
        assert np.mean([has_color(xy, MODEL_COLOR) for xy in model]) > 0.9
    side = png[:, W:]
    assert (np.abs(side.astype(int) - side[H - 1, W - 1]).max(-1) > 30).mean() > 0.02  # a body was rendered there
