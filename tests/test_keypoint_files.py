"""Users' keypoint files: every layout read, missing keypoints, person selection, the crop rule."""
import json

import numpy as np
import pytest
from real_data_helpers import (
    BODY25,
    COCO17,
    write_alphapose,
    write_coco_annotations,
    write_coco_results,
    write_mmpose_image,
    write_mmpose_video,
    write_openpose_folder,
    write_wholebody_annotations,
    write_wholebody_results,
)
from synth_helpers import scratch, tmp_path  # noqa: F401 (own temp folders: concurrent sessions)

from train.data.crop import crop_from_box, crop_from_center_scale
from train.data.image_folder import ImageFolder
from train.data.keypoint_files import KeypointFileError, read_keypoint_file, select_persons


def _persons(n=3, seed=0):
    rng = np.random.default_rng(seed)
    kp = np.concatenate([rng.uniform(50, 400, (n, 17, 2)), np.full((n, 17, 1), 2.0)], -1)
    lo, hi = kp[..., :2].min(1), kp[..., :2].max(1)
    return {"keypoints": kp, "bbox": np.concatenate([lo - 5, hi - lo + 10], 1),
            "image_id": np.array([7, 7, 9][:n]), "image_size": (480, 640)}


def test_crop_rule_round_trip_and_coco_numbers():
    c = crop_from_box([[10.0, 20.0, 40.0, 80.0]])
    assert c.cx[0] == 30 and c.cy[0] == 60 and c.side[0] == 100  # 1.25 x the longer side, centred
    uv = np.array([[[30.0, 60.0], [-20.0, 10.0], [80.0, 110.0]]])
    xy = c.to_normalized(uv)
    np.testing.assert_allclose(xy, [[[0, 0], [-1, -1], [1, 1]]])  # centre and the crop's outer corners
    np.testing.assert_allclose(c.to_pixels(xy), uv)
    s = crop_from_center_scale([[30.0, 60.0]], [0.5])
    assert s.side[0] == 100 and s.cx[0] == 30
    # the weak perspective of the crop, rewritten for image pixels, gives the same pixels
    cam = np.array([[0.8, 0.1, -0.2]])
    X = np.array([[[0.3, -0.5, 0.0]]])
    via_crop = c.to_pixels(cam[:, None, :1] * (X[..., :2] + cam[:, None, 1:]))
    ci = c.camera_to_pixels(cam)
    np.testing.assert_allclose(ci[:, None, :1] * (X[..., :2] + ci[:, None, 1:]), via_crop)


def test_coco_annotations_missing_keypoints_and_crowd(tmp_path):
    p = _persons()
    p["keypoints"][0, 3:5] = [0, 0, 0]          # v = 0: missing, not a keypoint at (0, 0)
    p["keypoints"][1, 6] = [0, 0, 1]            # v = 1 at (0, 0): labelled (occluded), kept as is
    crowd = {"id": 99, "image_id": 7, "iscrowd": 1, "bbox": [0, 0, 9, 9], "keypoints": [0] * 51}
    f = write_coco_annotations(tmp_path / "a.json", p, extra=[crowd])
    persons = read_keypoint_file(f)
    assert persons.format == "coco-annotations" and len(persons) == 4
    assert persons.image_id == [7, 7, 9, 7] and persons.person.tolist() == [0, 1, 0, 2]
    assert persons.image_file[0] == "000000000007.jpg"
    sel = select_persons(persons, min_keypoints=6, box_from="file")
    assert sel.index.tolist() == [0, 1, 2] and sel.skipped == {"crowd annotation": 1}
    assert sel.labelled[0].sum() == 15 and not sel.labelled[0, 3:5].any() and sel.labelled[1, 6]
    np.testing.assert_allclose(sel.bbox, p["bbox"])  # the file's box
    kp = select_persons(persons, min_keypoints=6)    # by default the labelled keypoints' own box
    lab = p["keypoints"][2, :, :2]
    np.testing.assert_allclose(kp.bbox[2], np.concatenate([lab.min(0), lab.max(0) - lab.min(0)]))


def test_results_without_box_low_scores_and_empty_persons(tmp_path):
    p = _persons()
    zero = {"image_id": 9, "category_id": 1, "keypoints": [0.0] * 51, "score": 0.0}
    low = {"image_id": 9, "category_id": 1, "score": 0.2,
           "keypoints": np.concatenate([p["keypoints"][0, :, :2], np.full((17, 1), 0.1)], 1).ravel().tolist()}
    f = write_coco_results(tmp_path / "r.json", p, extra=[zero, low], score=0.9)
    persons = read_keypoint_file(f)
    assert persons.format == "coco-results" and len(persons) == 5 and np.isnan(persons.bbox).all()
    sel = select_persons(persons, min_keypoints=6, keypoint_threshold=0.3)
    assert sel.index.tolist() == [0, 1, 2]
    assert sel.skipped == {"fewer than 6 keypoints": 2} and [r for r, _ in sel.skipped_rows] == [3, 4]
    lo, hi = p["keypoints"][..., :2].min(1), p["keypoints"][..., :2].max(1)
    np.testing.assert_allclose(sel.bbox, np.concatenate([lo, hi - lo], 1))  # the keypoints' own box
    # a person score threshold and a lower keypoint threshold
    sel = select_persons(persons, min_keypoints=6, keypoint_threshold=0.05, min_score=0.5)
    assert sel.index.tolist() == [0, 1, 2] and sel.skipped == {"fewer than 6 keypoints": 1, "score below 0.5": 1}


def test_openpose_body25_and_coco18(tmp_path):
    p = _persons()
    folder = write_openpose_folder(tmp_path / "op", p)
    persons = read_keypoint_file(folder)
    assert persons.format == "openpose" and persons.image_id == ["000000000007", "000000000007", "000000000009"]
    np.testing.assert_allclose(persons.keypoints[..., :2], p["keypoints"][..., :2])
    assert (persons.keypoints[..., 2] == 0.8).all()  # the neck (BODY_25 slot 1) is nowhere in COCO-17
    # one file of the COCO-18 model: nose, neck, R arm, L arm, R leg, L leg, eyes, ears
    op18 = ["nose", "neck", "R_shoulder", "R_elbow", "R_wrist", "L_shoulder", "L_elbow", "L_wrist", "R_hip",
            "R_knee", "R_ankle", "L_hip", "L_knee", "L_ankle", "R_eye", "L_eye", "R_ear", "L_ear"]
    k18 = np.zeros((18, 3))
    k18[[op18.index(n) for n in COCO17]] = p["keypoints"][2]
    (tmp_path / "img_keypoints.json").write_text(json.dumps({"people": [{"pose_keypoints_2d": k18.ravel().tolist()}]}))
    one = read_keypoint_file(tmp_path / "img_keypoints.json")
    assert one.image_id == ["img"]
    np.testing.assert_allclose(one.keypoints[0], p["keypoints"][2])
    assert BODY25.index("mid_hip") == 8  # the helper's table is the documented one


def _same_persons(persons, p, score):
    np.testing.assert_allclose(persons.keypoints[..., :2], p["keypoints"][..., :2])
    np.testing.assert_allclose(persons.keypoints[..., 2], score)


@pytest.mark.parametrize("K", [17, 26, 133])
def test_mmpose_inferencer_image_and_video_files(tmp_path, K):
    p = _persons()
    one = read_keypoint_file(write_mmpose_image(tmp_path / "frame_0007.json", p, [0, 1], K=K))
    assert one.format == "mmpose" and one.image_id == ["frame_0007", "frame_0007"] and one.person.tolist() == [0, 1]
    _same_persons(one, {"keypoints": p["keypoints"][:2]}, 0.8)
    np.testing.assert_allclose(one.bbox, p["bbox"][:2])           # xyxy read back as xywh
    np.testing.assert_allclose(one.score, 0.97)
    video = read_keypoint_file(write_mmpose_video(tmp_path / "video.json", p, K=K))
    assert video.format == "mmpose-video" and video.image_id == [7, 7, 9] and video.person.tolist() == [0, 1, 0]
    _same_persons(video, p, 0.8)
    np.testing.assert_allclose(video.bbox, p["bbox"])
    # a folder of per-image files, as pred_out_dir holds them
    (tmp_path / "dir").mkdir()
    write_mmpose_image(tmp_path / "dir" / "a.json", p, [0, 1], K=K)
    write_mmpose_image(tmp_path / "dir" / "b.json", p, [2], K=K)
    folder = read_keypoint_file(tmp_path / "dir")
    assert folder.format == "mmpose" and folder.image_id == ["a", "a", "b"]
    _same_persons(folder, p, 0.8)


@pytest.mark.parametrize("K", [17, 26])
def test_alphapose_coco17_and_halpe26(tmp_path, K):
    p = _persons()
    persons = read_keypoint_file(write_alphapose(tmp_path / "alphapose-results.json", p, K=K))
    assert persons.format == "alphapose" and persons.image_id == ["000000000007.jpg"] * 2 + ["000000000009.jpg"]
    _same_persons(persons, p, 0.8)
    np.testing.assert_allclose(persons.bbox, p["bbox"])           # `box` is xywh
    assert persons.image_file == persons.image_id                 # ids are file names: images found by name


def test_coco_wholebody_results_and_annotations(tmp_path):
    p = _persons()
    res = read_keypoint_file(write_wholebody_results(tmp_path / "wb_results.json", p))
    assert res.format == "coco-wholebody-results" and res.image_id == [7, 7, 9]
    _same_persons(res, p, 0.8)
    ann = read_keypoint_file(write_wholebody_annotations(tmp_path / "coco_wholebody_val.json", p))
    assert ann.format == "coco-wholebody-annotations" and ann.image_file[0] == "000000000007.jpg"
    _same_persons(ann, p, 1.0)
    np.testing.assert_allclose(ann.bbox, p["bbox"])


@pytest.mark.parametrize("content, needle", [
    ("{not json", "not valid JSON"),
    (json.dumps({"foo": 1}), "not a keypoint file layout that is read; those are: COCO annotations"),
    (json.dumps([[1, 2, 3]]), "not a keypoint file layout that is read"),
    (json.dumps([{"keypoints": [[1.0, 2.0]] * 17}]), "[0].keypoint_scores: missing"),
    (json.dumps([{"keypoints": [[1.0, 2.0]] * 17, "keypoint_scores": [0.5] * 17, "bbox": [[5, 5, 1, 9]]}]),
     "[0].bbox: x2 < x1"),
    (json.dumps([{"frame_id": 0, "instances": [{"keypoints": [[1.0, 2.0]] * 12, "keypoint_scores": [1] * 12}]}]),
     "[0].instances[0].keypoints: expected K x [x, y] with K in [17, 26, 133, 136], found 12"),
    (json.dumps([{"image_id": 1, "keypoints": [1.0] * 48}]), "[0].keypoints: expected 51 numbers"),
    (json.dumps([{"image_id": 1, "keypoints": [1.0] * 50 + ["x"]}]), "[0].keypoints[50]: expected a finite number"),
    (json.dumps([{"keypoints": [1.0] * 51}]), "[0].image_id: missing"),
    (json.dumps([{"image_id": 1, "keypoints": [1.0] * 51, "bbox": [0, 0, -1, 5]}]), "[0].bbox: negative width"),
    (json.dumps({"images": [], "annotations": [{"image_id": 1, "keypoints": [1.0] * 51, "bbox": [1, 2]}]}),
     "annotations[0].bbox: expected 4 numbers"),
    (json.dumps({"people": [{"pose_keypoints_2d": [1.0] * 60}]}), "people[0].pose_keypoints_2d: expected 75"),
])
def test_bad_files_name_the_file_and_field(tmp_path, content, needle):
    f = tmp_path / "bad.json"
    f.write_text(content)
    with pytest.raises(KeypointFileError) as e:
        read_keypoint_file(f)
    assert needle in str(e.value) and str(f) in str(e.value)


def test_image_folder_finds_by_name_and_number(tmp_path):
    for name in ("000000000139.jpg", "frame_a.png", "sub/000000000007.jpg"):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_bytes(b"x")
    f = ImageFolder(tmp_path)
    assert f.find(139).name == "000000000139.jpg" and f.find("frame_a").name == "frame_a.png"
    assert f.find(7, "sub/000000000007.jpg").name == "000000000007.jpg" and f.find(8) is None
