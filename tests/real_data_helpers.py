"""Files of users' data written by the tests: a tiny body model with a COCO-17 regressor,
persons posed with it and projected, and those persons in every input layout
(COCO annotations, COCO results, OpenPose BODY_25, the field's npz files)."""
import json

import numpy as np
from synth_helpers import write_model

COCO17 = ["nose", "L_eye", "R_eye", "L_ear", "R_ear", "L_shoulder", "R_shoulder", "L_elbow", "R_elbow",
          "L_wrist", "R_wrist", "L_hip", "R_hip", "L_knee", "R_knee", "L_ankle", "R_ankle"]
#: OpenPose BODY_25 and SPIN's 24 joints, written out from their documentation
BODY25 = ["nose", "neck", "R_shoulder", "R_elbow", "R_wrist", "L_shoulder", "L_elbow", "L_wrist", "mid_hip",
          "R_hip", "R_knee", "R_ankle", "L_hip", "L_knee", "L_ankle", "R_eye", "L_eye", "R_ear", "L_ear",
          "L_big_toe", "L_small_toe", "L_heel", "R_big_toe", "R_small_toe", "R_heel"]
SPIN24 = ["R_ankle", "R_knee", "R_hip", "L_hip", "L_knee", "L_ankle", "R_wrist", "R_elbow", "R_shoulder",
          "L_shoulder", "L_elbow", "L_wrist", "neck", "head_top", "pelvis", "thorax", "spine", "jaw", "head",
          "nose", "L_eye", "R_eye", "L_ear", "R_ear"]
SMPL24 = ["pelvis", "L_hip", "R_hip", "spine1", "L_knee", "R_knee", "spine2", "L_ankle", "R_ankle", "spine3",
          "L_foot", "R_foot", "neck", "L_collar", "R_collar", "head", "L_shoulder", "R_shoulder", "L_elbow",
          "R_elbow", "L_wrist", "R_wrist", "L_hand", "R_hand"]
BODY25_OF_COCO = [BODY25.index(n) for n in COCO17]
SPIN_OF_COCO = [SPIN24.index(n) for n in COCO17]
SPIN_OF_SMPL = {j: SPIN24.index(n) for j, n in enumerate(SMPL24) if n in SPIN24}
TINY_NET = {"d_model": 32, "num_heads": 2, "gcn_hidden": 32, "gcn_blocks": 1}
RX_PI = np.array([1.0, -1.0, -1.0])  # body frame (y up) -> camera frame (y down, facing the camera)


def tiny_body_file(path, seed=0):
    """The synth tests' body-like model (a few hundred vertices, a ``kp_coco17`` regressor)."""
    return write_model(path, seed=seed)


def posed_persons(body_path, n, seed=0, image_size=(480, 640)):
    """``n`` posed bodies projected into images: dict of keypoints (n, 17, 3) px (v = 2), joints
    (n, 24, 3) camera frame, bbox (n, 4) the keypoints' tight box, image_id (n,), the image size."""
    from smpl_layer import BodyModel

    body = BodyModel.load(body_path)
    rng = np.random.default_rng(seed)
    pose = rng.normal(0, 0.25, (n, 72)).astype(np.float32)
    pose[:, :3] = 0
    out = body(pose, np.zeros((n, 10), np.float32))
    kp3 = body.keypoints(pose, np.zeros((n, 10), np.float32), keypoint_set="coco17") * RX_PI
    joints = out.joints * RX_PI
    kp3, joints = kp3 - joints[:, :1], joints - joints[:, :1]
    h, w = image_size
    f = rng.uniform(150, 250, n)                      # pixels per metre
    c = np.stack([rng.uniform(0.3 * w, 0.7 * w, n), rng.uniform(0.35 * h, 0.65 * h, n)], 1)
    uv = c[:, None] + f[:, None, None] * kp3[..., :2]
    kp = np.concatenate([uv, np.full((n, 17, 1), 2.0)], -1)
    lo, hi = uv.min(1), uv.max(1)
    bbox = np.concatenate([lo, hi - lo], 1)
    return {"keypoints": kp, "joints": joints, "bbox": bbox, "image_id": np.arange(n) // 2 + 1,
            "image_size": image_size}


def write_coco_annotations(path, persons, extra=()):
    images = [{"id": int(i), "file_name": f"{int(i):012d}.jpg", "height": persons["image_size"][0],
               "width": persons["image_size"][1]} for i in sorted(set(persons["image_id"].tolist()))]
    anns = [{"id": k, "image_id": int(persons["image_id"][k]), "category_id": 1, "iscrowd": 0,
             "bbox": persons["bbox"][k].tolist(), "num_keypoints": 17,
             "keypoints": persons["keypoints"][k].ravel().tolist()} for k in range(len(persons["image_id"]))]
    path.write_text(json.dumps({"images": images, "annotations": anns + list(extra),
                                "categories": [{"id": 1, "name": "person"}]}))
    return path


def write_coco_results(path, persons, extra=(), with_bbox=False, score=0.9):
    rows = []
    for k in range(len(persons["image_id"])):
        kp = persons["keypoints"][k].copy()
        kp[:, 2] = score
        r = {"image_id": int(persons["image_id"][k]), "category_id": 1, "keypoints": kp.ravel().tolist(),
             "score": 0.95}
        if with_bbox:
            r["bbox"] = persons["bbox"][k].tolist()
        rows.append(r)
    path.write_text(json.dumps(rows + list(extra)))
    return path


def write_openpose_folder(folder, persons):
    folder.mkdir(parents=True, exist_ok=True)
    by_image = {}
    for k, iid in enumerate(persons["image_id"].tolist()):
        b25 = np.zeros((25, 3))
        b25[BODY25_OF_COCO] = persons["keypoints"][k]
        b25[BODY25_OF_COCO, 2] = 0.8
        b25[1] = [1.0, 2.0, 0.9]  # the neck: no COCO counterpart, must be ignored
        by_image.setdefault(iid, []).append({"person_id": [-1], "pose_keypoints_2d": b25.ravel().tolist()})
    for iid, people in by_image.items():
        (folder / f"{int(iid):012d}_keypoints.json").write_text(json.dumps({"version": 1.3, "people": people}))
    return folder


def write_spin_npz(path, persons, with_s=True, imgnames=None, **extra):
    """The persons in the field's npz layout: ``part`` from the keypoints (SPIN slots of COCO-17),
    crop = the COCO rule on the keypoints' box (centre, 1.25 x longer side / 200)."""
    n = len(persons["image_id"])
    part = np.zeros((n, 24, 3))
    part[:, SPIN_OF_COCO, :2] = persons["keypoints"][..., :2]
    part[:, SPIN_OF_COCO, 2] = 1.0
    b = persons["bbox"]
    center = b[:, :2] + b[:, 2:] / 2
    scale = 1.25 * b[:, 2:].max(1) / 200.0
    names = imgnames if imgnames is not None else np.array([f"images/{int(i):012d}.jpg" for i in persons["image_id"]])
    arrays = {"imgname": np.asarray(names, str), "center": center, "scale": scale, "part": part}
    if with_s:
        s = np.zeros((n, 24, 4))
        for j, sp in SPIN_OF_SMPL.items():
            s[:, sp, :3] = persons["joints"][:, j]
            s[:, sp, 3] = 1.0
        arrays["S"] = s
    arrays.update(extra)
    np.savez(path, **arrays)
    return path


def write_images(folder, persons, color=(40, 60, 80)):
    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    h, w = persons["image_size"]
    for iid in sorted(set(persons["image_id"].tolist())):
        img = np.zeros((h, w, 3), np.uint8)
        img[:] = color
        cv2.imwrite(str(folder / f"{int(iid):012d}.jpg"), img)
    return folder


#: Halpe-26 after the 17 COCO keypoints (AlphaPose's documentation): head, neck, hip, toes, heels
HALPE_EXTRA = ["head", "neck", "hip", "L_big_toe", "R_big_toe", "L_small_toe", "R_small_toe", "L_heel", "R_heel"]


def _body_first(persons, k, K, score, fill=7.0):
    """Person k's keypoints as K x [x, y, score]: the 17 COCO ones first, then filler the readers must ignore."""
    out = np.full((K, 3), fill)
    out[:17, :2] = persons["keypoints"][k, :, :2]
    out[:17, 2] = score
    return out


def _xyxy(b):
    return [float(b[0]), float(b[1]), float(b[0] + b[2]), float(b[1] + b[3])]


def write_mmpose_image(path, persons, k_list, K=17, score=0.8):
    """One image's MMPose 1.x inferencer file (``pred_out_dir``): a list of instances as
    ``split_instances`` writes them (``bbox`` a one-element list of xyxy)."""
    insts = []
    for k in k_list:
        kp = _body_first(persons, k, K, score)
        insts.append({"keypoints": kp[:, :2].tolist(), "keypoint_scores": kp[:, 2].tolist(),
                      "bbox": [_xyxy(persons["bbox"][k])], "bbox_score": 0.97})
    path.write_text(json.dumps(insts))
    return path


def write_mmpose_video(path, persons, K=17, score=0.8):
    """A video's MMPose 1.x inferencer file: ``[{frame_id, instances}]``, frame = image id."""
    frames = []
    for iid in sorted(set(persons["image_id"].tolist())):
        insts = []
        for k in np.flatnonzero(persons["image_id"] == iid):
            kp = _body_first(persons, k, K, score)
            insts.append({"keypoints": kp[:, :2].tolist(), "keypoint_scores": kp[:, 2].tolist(),
                          "bbox": [_xyxy(persons["bbox"][k])], "bbox_score": 0.97})
        frames.append({"frame_id": int(iid), "instances": insts})
    path.write_text(json.dumps(frames))
    return path


def write_alphapose(path, persons, K=17, score=0.8):
    """AlphaPose's results file: ``image_id`` the image's file name, ``box`` xywh, ``idx`` the track."""
    rows = [{"image_id": f"{int(persons['image_id'][k]):012d}.jpg", "category_id": 1,
             "keypoints": _body_first(persons, k, K, score).ravel().tolist(), "score": 2.7,
             "box": persons["bbox"][k].tolist(), "idx": [float(k)]} for k in range(len(persons["image_id"]))]
    path.write_text(json.dumps(rows))
    return path


def write_wholebody_results(path, persons, score=0.8):
    """COCO-WholeBody results: 133 keypoints (body first) in ``keypoints``."""
    rows = [{"image_id": int(persons["image_id"][k]), "category_id": 1, "score": 0.9,
             "keypoints": _body_first(persons, k, 133, score).ravel().tolist()}
            for k in range(len(persons["image_id"]))]
    path.write_text(json.dumps(rows))
    return path


def write_wholebody_annotations(path, persons):
    """COCO-WholeBody annotations: the body in ``keypoints``, the rest in their own keys."""
    write_coco_annotations(path, persons)
    data = json.loads(path.read_text())
    for a in data["annotations"]:
        a.update(foot_kpts=[1.0] * 18, face_kpts=[1.0] * 204, lefthand_kpts=[1.0] * 63, righthand_kpts=[1.0] * 63,
                 face_box=[0, 0, 1, 1], lefthand_box=[0, 0, 1, 1], righthand_box=[0, 0, 1, 1],
                 face_valid=True, lefthand_valid=True, righthand_valid=True, foot_valid=True)
    path.write_text(json.dumps(data))
    return path


#: the 17-joint orders as MMPose's body3d dataset files document them (Human3.6M; MPI-INF-3DHP's test set)
H36M17 = ["pelvis", "R_hip", "R_knee", "R_ankle", "L_hip", "L_knee", "L_ankle", "spine", "thorax", "neck_base",
          "head", "L_shoulder", "L_elbow", "L_wrist", "R_shoulder", "R_elbow", "R_wrist"]
MPI3DHP17 = ["head_top", "neck", "R_shoulder", "R_elbow", "R_wrist", "L_shoulder", "L_elbow", "L_wrist", "R_hip",
             "R_knee", "R_ankle", "L_hip", "L_knee", "L_ankle", "pelvis", "spine", "head"]


def _named_3d(joints):
    """The datasets' joint names on the posed SMPL joints (camera frame, y down): the limbs, pelvis and head
    by name; thorax / neck = SMPL's neck, spine = SMPL's spine1, the head top 10 cm above the head."""
    j = {n: joints[:, i] for i, n in enumerate(SMPL24)}
    out = {n: j[n] for n in SMPL24 if n in SPIN24}
    out.update(thorax=j["neck"], spine=j["spine1"], neck_base=0.5 * (j["neck"] + j["head"]),
               head_top=j["head"] + np.array([0.0, -0.1, 0.0]))
    return out


def write_body3d_npz(path, persons, order, imgnames=None):
    """The persons in a 17-joint file of MMPose's body3d layout (``part`` (N, 17, 3), ``S`` (N, 17, 4)):
    2D for the limb joints COCO-17 shares (the rest unlabelled), 3D for every joint of ``order``."""
    n = len(persons["image_id"])
    part, s = np.zeros((n, 17, 3)), np.zeros((n, 17, 4))
    named = _named_3d(persons["joints"])
    for j, name in enumerate(order):
        if name in COCO17 and "_" in name and name.split("_")[1] not in ("eye", "ear"):
            part[:, j, :2] = persons["keypoints"][:, COCO17.index(name), :2]
            part[:, j, 2] = 1.0
        s[:, j, :3], s[:, j, 3] = named[name], 1.0
    b = persons["bbox"]
    names = imgnames if imgnames is not None else np.array([f"images/{int(i):012d}.jpg" for i in persons["image_id"]])
    np.savez(path, imgname=np.asarray(names, str), center=b[:, :2] + b[:, 2:] / 2,
             scale=1.25 * b[:, 2:].max(1) / 200.0, part=part, S=s)
    return path
