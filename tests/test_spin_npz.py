"""The field's preprocessed npz files: layout checks, the sample a row becomes, and training on it."""
import cv2
import numpy as np
import pytest
import torch
from real_data_helpers import COCO17, SMPL24, SPIN24, TINY_NET, posed_persons, tiny_body_file, write_spin_npz
from synth_helpers import scratch, tmp_path  # noqa: F401 (own temp folders: concurrent sessions)
from train_stubs import model_spec_for

from smpl_layer.keypoints import COCO17_FLIP, SMPL24_FLIP
from train.data.augment import FlipMaps
from train.data.build import build_source, detect_kind
from train.data.config import AugmentConfig, DataConfig, SourceConfig
from train.data.sample import IMAGENET_MEAN, IMAGENET_STD
from train.data.spin_npz import SpinFileError, SpinNpzSource, read_spin_npz

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def body(scratch):  # noqa: F811
    return tiny_body_file(scratch / "body.npz")


@pytest.fixture(scope="module")
def persons(body):
    return posed_persons(body, 4, seed=1)


def test_reads_the_layout(tmp_path, persons):
    f = write_spin_npz(tmp_path / "h36m.npz", persons, pose=np.zeros((4, 72)), shape=np.zeros((4, 10)),
                       gender=np.array(["m", "f", "male", "F"]))
    a = read_spin_npz(f)
    assert len(a) == 4 and a.S.shape == (4, 24, 4) and a.has_smpl.all()
    assert a.gender.tolist() == ["m", "f", "m", "f"]
    np.testing.assert_allclose(a.crops.side, 1.25 * persons["bbox"][:, 2:].max(1))
    d = dict(np.load(f))
    d.pop("part")  # a release without 2D: usable with its images only
    np.savez(tmp_path / "nopart.npz", **d)
    assert not read_spin_npz(tmp_path / "nopart.npz").has_part
    with pytest.raises(SpinFileError, match="no 'part'.*--image-root"):
        SpinNpzSource(tmp_path / "nopart.npz")


@pytest.mark.parametrize("change, needle", [
    (lambda d: d.pop("center"), "missing key(s) ['center']"),
    (lambda d: d.update(part=d["part"][:, :20]), "key 'part' should be (N, 24, 3) (SPIN's joints) or (N, 17, 3) "
                                                 "(Human3.6M's / MPI-INF-3DHP's) with N = 4, found (4, 20, 3)"),
    (lambda d: d.update(part=d["part"][:, :17]), "'part' has 17 joints and 'S' 24; expected the same"),
    (lambda d: d.update(S=d["S"] * 1000), "key 'S' should be metres"),
    (lambda d: d.update(imgname=np.array(list(d["imgname"]), dtype=object)), "stored as Python objects"),
    (lambda d: d["center"].__setitem__((2, 0), np.nan), "key 'center' holds NaN or inf (first at row 2)"),
    (lambda d: d.update(scale=-d["scale"]), "key 'scale' must be > 0"),
    (lambda d: d.update(pose=np.zeros((4, 72))), "has pose but no 'shape'"),
    (lambda d: d.update(gender=np.array(["m", "x", "f", "f"])), "key 'gender' holds ['x']"),
    (lambda d: d.update(S=np.zeros((4, 17, 4)), part=d["part"][:, :17]),
     "without the labelled head, ankles, pelvis and shoulders that tell Human3.6M's order"),
])
def test_bad_files_name_the_key(tmp_path, persons, change, needle):
    f = write_spin_npz(tmp_path / "a.npz", persons)
    d = dict(np.load(f))
    change(d)
    np.savez(f, **d)
    with pytest.raises(SpinFileError) as e:
        read_spin_npz(f)
    assert needle in str(e.value) and str(f) in str(e.value)


def test_sample_input_3d_and_image(tmp_path, persons):
    p = persons
    imgs = tmp_path / "root"
    (imgs / "images").mkdir(parents=True)
    for k, iid in enumerate(p["image_id"]):  # a white dot at each person's nose
        img = np.zeros((*p["image_size"], 3), np.uint8)
        c, r = (int(v) for v in p["keypoints"][k, 0, :2])
        img[r - 1:r + 2, c - 1:c + 2] = 255
        p["keypoints"][k, 0, :2] = [c + 0.5, r + 0.5]
        cv2.imwrite(str(imgs / "images" / f"{k}.png"), img)
    f = write_spin_npz(tmp_path / "a.npz", p, imgnames=[f"images/{k}.png" for k in range(4)])
    src = SpinNpzSource(f, keypoint_names=COCO17, joint_names=SMPL24, image_root=str(imgs), image_size=64)
    s = src.get(1)
    b = p["bbox"][1]
    side, c = 1.25 * b[2:].max(), b[:2] + b[2:] / 2
    want = (p["keypoints"][1, :, :2] - c) / (side / 2)  # the file's crop, normalised
    np.testing.assert_allclose(s["keypoints_2d"][:, :2], want, atol=1e-5)
    assert (s["keypoints_2d"][:, 2] == 1).all() and s["has_2d"] == 1 and s["has_image"] == 1
    img = s["image"].transpose(1, 2, 0) * IMAGENET_STD + IMAGENET_MEAN
    r, col = np.unravel_index(np.argmax(img.sum(-1)), img.shape[:2])
    u = (s["keypoints_2d"][0, :2] + 1) * 32
    assert abs(u[0] - (col + 0.5)) < 1.5 and abs(u[1] - (r + 0.5)) < 1.5
    # 3D: S on the same-named SMPL joints, root-relative; the others NaN (no label)
    j = s["joints_3d"]
    named = [i for i, n in enumerate(SMPL24) if n in SPIN24]
    np.testing.assert_allclose(j[named], p["joints"][1][named] - p["joints"][1][0], atol=1e-6)
    assert np.isnan(j[[i for i in range(24) if i not in named]]).all() and s["has_3d"] == 1
    # a flip moves the NaN rows with their joints and swaps the sides
    flip = SpinNpzSource(f, augment=AugmentConfig(flip_prob=1.0), flip_maps=FlipMaps(COCO17_FLIP, SMPL24_FLIP),
                         keypoint_names=COCO17, joint_names=SMPL24)
    g = flip.get(1, np.random.default_rng(0))["joints_3d"]
    np.testing.assert_allclose(g[1], j[2] * [-1, 1, 1], atol=1e-6)  # L_hip <- mirrored R_hip
    assert np.array_equal(np.isnan(g[:, 0]), np.isnan(j[SMPL24_FLIP, 0]))
    # without S or images: 2D only
    plain = SpinNpzSource(write_spin_npz(tmp_path / "b.npz", p, with_s=False), joint_names=SMPL24).get(0)
    assert plain["has_3d"] == 0 and plain["has_image"] == 0 and "image" not in plain


def test_as_a_training_source_and_masked_losses(tmp_path, body, persons, capsys):
    from tools.cli import main
    from train.data.collate import collate
    from train.evaluation.evaluate import batch_metrics
    from train.evaluation.metrics import mpjpe
    from train.tasks.spec import build_task

    f = write_spin_npz(tmp_path / "h36m.npz", persons)
    assert detect_kind(str(f)) == "spin"
    task = build_task(model_spec_for({"name": "keypoint-only", "body_model": body, "xformer": TINY_NET}))
    src = build_source("h36m", SourceConfig(path=str(f)), DataConfig(), task, "train")
    assert src.kind == "spin" and len(src) == 4
    batch = collate([src.get(i) for i in range(4)])
    task.model.train()
    out = task.forward(task.model, batch)
    total, terms = task.loss(out, batch)
    assert torch.isfinite(total)
    gt = batch["joints_3d"]
    lab = torch.isfinite(gt).all(-1)
    pred = out.kp.joints - out.kp.joints[:, :1]
    want = ((pred - torch.nan_to_num(gt)).abs() * lab[..., None]).sum() / (lab.sum() * 3)
    assert torch.allclose(terms["kp/joints"], want, rtol=1e-5)  # L_J over the labelled joints only
    m = batch_metrics({"joints": out.kp.joints.detach()}, batch)["mpjpe"]
    ref = torch.stack([mpjpe(out.kp.joints.detach()[i:i + 1, lab[i]], gt[i:i + 1, lab[i]]) for i in range(4)])
    torch.testing.assert_close(m, ref)
    # `xformer train --data h36m=FILE.npz --image-root DIR` puts the root on the npz source
    assert main(["train", "--data", f"h36m={f}", "--image-root", str(tmp_path), "--print-config"]) == 0
    cfg = capsys.readouterr().out
    assert f"image_root: {tmp_path}" in cfg
