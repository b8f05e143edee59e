"""`xformer predict`: a checkpoint trained here (the project's trainer, a tiny set of the field's npz
layout) run on the same persons in every input layout, as a user would (subprocesses)."""
import json
import os
import re

import numpy as np
import pytest
import torch
from real_data_helpers import (
    TINY_NET,
    posed_persons,
    tiny_body_file,
    write_alphapose,
    write_coco_annotations,
    write_coco_results,
    write_images,
    write_mmpose_video,
    write_openpose_folder,
    write_spin_npz,
)
from synth_helpers import cli, scratch, tmp_path  # noqa: F401 (own temp folders: concurrent sessions)
from train_stubs import model_spec_for

torch.set_num_threads(1)
N = 6


@pytest.fixture(scope="module")
def trained(scratch):  # noqa: F811
    """A keypoint-only checkpoint trained to convergence on N persons (2D only, L_proj), as weights file."""
    from train.config import config_from_dict
    from train.engine.launch import run_training
    from train.tasks.weights import export_weights

    old = os.environ.get("XFORMER_CACHE_DIR")
    os.environ["XFORMER_CACHE_DIR"] = str(scratch / "cache")
    body = tiny_body_file(scratch / "body.npz")
    persons = posed_persons(body, N, seed=0)
    npz = write_spin_npz(scratch / "train.npz", persons, with_s=False)
    cfg = config_from_dict({
        "model": {"name": "keypoint-only", "body_model": body, "xformer": TINY_NET},
        "data": {"train": {"tiny": {"path": str(npz)}}, "batch_size": N},
        "optim": {"lr": 3e-3},
        "train": {"max_steps": 400, "out_dir": str(scratch / "run"), "val_every": 0, "ckpt_every": 0,
                  "log_every": 100, "progress": False, "num_visualize": 0}})
    run_training(cfg)
    weights = export_weights(scratch / "run", scratch / "weights.pt", {"trained_on": "test persons"})
    yield {"body": body, "persons": persons, "weights": weights, "run": scratch / "run", "dir": scratch}
    if old is None:
        os.environ.pop("XFORMER_CACHE_DIR", None)
    else:
        os.environ["XFORMER_CACHE_DIR"] = old


def _predict(ckpt, keypoints, out, *extra, capsys=None):
    """`xformer predict` in a subprocess, or in this process (faster) when given ``capsys``."""
    args = ["predict", ckpt, "--keypoints", keypoints, "--out", out, *extra]
    if capsys is None:
        r = cli(*args)
        assert r.returncode == 0, r.stderr
    else:
        from tools.cli import main

        rc = main([str(a) for a in args])
        r = capsys.readouterr()
        assert rc == 0, r.err
    return r, dict(np.load(out / "predictions.npz"))


def _regressor_and_faces(body):
    z = np.load(body)
    return z["kp_coco17"].astype(np.float64), z["f"].astype(np.int64)


def test_weights_file_is_weights_only(trained):
    ck = torch.load(trained["weights"], weights_only=True)
    assert set(ck) == {"format", "model", "model_spec", "config_json", "card_json", "step"}
    assert json.loads(ck["card_json"]) == {"trained_on": "test persons"} and ck["step"] == 400
    assert json.loads(ck["config_json"])["model"]["name"] == "keypoint-only"
    assert all(isinstance(v, torch.Tensor) for v in ck["model"].values())


def test_annotations_reprojection_matches_the_input(trained, tmp_path):
    p = trained["persons"]
    ann = write_coco_annotations(tmp_path / "ann.json", p)
    r, z = _predict(trained["weights"], ann, tmp_path / "out")
    assert set(z) == {"image_id", "person", "bbox", "joints_3d", "vertices", "camera", "keypoints_2d", "pose", "betas"}
    assert z["image_id"].tolist() == p["image_id"].tolist() and z["person"].tolist() == [0, 1] * (N // 2)
    np.testing.assert_allclose(z["bbox"], p["bbox"], rtol=1e-6)
    reg, faces = _regressor_and_faces(trained["body"])
    assert z["joints_3d"].shape == (N, 24, 3) and z["vertices"].shape == (N, reg.shape[1], 3)
    assert np.abs(z["joints_3d"][:, 0]).max() < 1e-6  # root-relative
    # the mesh and joints are the body model's for the written pose and betas (the layer re-run here)
    from smpl_layer import BodyModel

    assert z["pose"].shape == (N, 72) and z["betas"].shape == (N, 10)
    layer = BodyModel.load(trained["body"])(z["pose"], z["betas"])
    root = layer.joints[:, :1]
    np.testing.assert_allclose(z["vertices"], layer.vertices - root, atol=1e-6)
    np.testing.assert_allclose(z["joints_3d"], layer.joints - root, atol=1e-6)
    # keypoints_2d is the model's keypoint regressor on the mesh, through the camera and the crop
    b = z["bbox"].astype(np.float64)
    cx, cy, side = b[:, 0] + b[:, 2] / 2, b[:, 1] + b[:, 3] / 2, 1.25 * b[:, 2:].max(1)
    k3 = np.einsum("kv,nvc->nkc", reg, z["vertices"].astype(np.float64))
    cam = z["camera"].astype(np.float64)
    xn = cam[:, None, :1] * (k3[..., :2] + cam[:, None, 1:])
    px = np.stack([cx[:, None] + xn[..., 0] * side[:, None] / 2, cy[:, None] + xn[..., 1] * side[:, None] / 2], -1)
    np.testing.assert_allclose(z["keypoints_2d"], px, atol=1e-3)
    # ... and after training to convergence the network's own mesh lands on the input keypoints; the
    # body model fitted to it stays near (this network saw 2D only: its 3D need not be a body's)
    net = _network_keypoints(trained["weights"], p, reg, (cx, cy, side))
    err = np.linalg.norm(net - p["keypoints"][..., :2], axis=-1)
    # (the 90th percentile was under 10 px with the template-fitted up-sampling; 10.8 px with the
    # part-wise 8-non-zero one of train.model.mesh_hierarchy.body_hierarchy_config)
    assert np.median(err) < 1.5 and np.quantile(err, 0.9) < 12, np.round(err, 1)
    err = np.linalg.norm(z["keypoints_2d"] - p["keypoints"][..., :2], axis=-1)
    assert np.median(err) < 30, np.round(err, 1)
    assert re.search(r"predicted 6 persons, skipped 0; keypoint branch, \d+ persons/s", r.stdout), r.stdout


def _network_keypoints(weights, p, reg, crop):
    """The network's own mesh (up-sampled, not the body model) re-projected, in this process."""
    from train.tasks.weights import load_task

    task = load_task(str(weights)).task.model.eval()
    cx, cy, side = crop
    b = p["bbox"]
    kin = np.concatenate([(p["keypoints"][..., :2] - (b[:, None, :2] + b[:, None, 2:] / 2)) / (side[:, None, None] / 2),
                          np.ones((N, 17, 1))], -1).astype(np.float32)
    with torch.no_grad():
        out = task(keypoints=torch.from_numpy(kin[..., :2]), keypoint_confidence=torch.from_numpy(kin[..., 2]))
    k3 = np.einsum("kv,nvc->nkc", reg, out.vertices.double().numpy())
    cam = out.camera.double().numpy()
    xn = cam[:, None, :1] * (k3[..., :2] + cam[:, None, 1:])
    return np.stack([cx[:, None] + xn[..., 0] * side[:, None] / 2, cy[:, None] + xn[..., 1] * side[:, None] / 2], -1)


def test_every_layout_gives_the_same_bodies(trained, tmp_path, capsys):
    p = trained["persons"]
    _, ref = _predict(trained["weights"], write_coco_annotations(tmp_path / "ann.json", p), tmp_path / "a",
                      capsys=capsys)
    zero = {"image_id": 1, "category_id": 1, "keypoints": [0.0] * 51, "score": 0.0}
    low_kp = p["keypoints"][0].copy()
    low_kp[:, 2] = 0.1
    low = {"image_id": 2, "category_id": 1, "keypoints": low_kp.ravel().tolist(), "score": 0.1}
    # no bbox: the keypoints' box; scores 1, as the annotations' labelled keypoints count
    res = write_coco_results(tmp_path / "res.json", p, extra=[zero, low], score=1.0)
    r, z = _predict(trained["weights"], res, tmp_path / "r")  # a subprocess
    assert "predicted 6 persons, skipped 2 (2 fewer than 6 keypoints)" in r.stdout
    skipped = json.loads((tmp_path / "r" / "skipped.json").read_text())["skipped"]
    assert [(s["image_id"], s["person"]) for s in skipped] == [(1, 2), (2, 2)]
    op = write_openpose_folder(tmp_path / "openpose", p)  # confidences 0.8
    _, o = _predict(trained["weights"], op, tmp_path / "o", capsys=capsys)
    assert o["image_id"].tolist() == [f"{i:012d}" for i in p["image_id"]]
    _, o_res = _predict(trained["weights"], write_coco_results(tmp_path / "res8.json", p, score=0.8),
                        tmp_path / "r8", capsys=capsys)
    # the detectors' own files: MMPose 1.x per video (xyxy boxes), AlphaPose Halpe-26 (xywh `box`)
    _, m = _predict(trained["weights"], write_mmpose_video(tmp_path / "video.json", p, K=133), tmp_path / "m",
                    capsys=capsys)
    assert m["image_id"].tolist() == p["image_id"].tolist()
    _, a = _predict(trained["weights"], write_alphapose(tmp_path / "alphapose-results.json", p, K=26),
                    tmp_path / "h", capsys=capsys)
    assert a["image_id"].tolist() == [f"{i:012d}.jpg" for i in p["image_id"]]
    # the same keypoints and scores: the same bodies
    for other, base in ((z, ref), (o, o_res), (m, o_res), (a, o_res)):
        for k in ("joints_3d", "vertices", "camera", "pose", "betas"):
            np.testing.assert_allclose(other[k], base[k], atol=2e-5, err_msg=k)
        # pixels of a few hundred: float32 steps of 3e-5 (the batches differ between layouts)
        np.testing.assert_allclose(other["keypoints_2d"], base["keypoints_2d"], atol=1e-4)


def test_meshes_load_back_and_overlays_line_up(trained, tmp_path, capsys):
    import cv2
    import trimesh

    p = trained["persons"]
    images = write_images(tmp_path / "img", p, color=(0, 0, 0))
    ann = write_coco_annotations(tmp_path / "ann.json", p)
    _, z = _predict(trained["weights"], ann, tmp_path / "out", "--meshes", "obj", "--images", images, "--overlays",
                    "--no-overlay-keypoints", capsys=capsys)
    _, faces = _regressor_and_faces(trained["body"])
    for i in range(N):
        m = trimesh.load(tmp_path / "out" / "meshes" / f"{z['image_id'][i]}_{z['person'][i]:02d}.obj", process=False)
        np.testing.assert_allclose(m.vertices, z["vertices"][i], atol=1e-5)
        assert np.array_equal(m.faces, faces)
    _predict(trained["weights"], ann, tmp_path / "glb", "--meshes", "glb", capsys=capsys)
    assert trimesh.load(tmp_path / "glb" / "meshes" / "1_00.glb", force="mesh", process=False).vertices.shape[0] \
        == z["vertices"].shape[1]
    # image 1 holds persons 0 and 1: the painted pixels span the projected mesh vertices
    png = cv2.imread(str(tmp_path / "out" / "overlays" / "1.png"))
    assert png.shape[:2] == p["image_size"]
    ys, xs = np.nonzero(png.max(-1) > 30)
    b = z["bbox"][:2].astype(np.float64)
    cx, cy, side = b[:, 0] + b[:, 2] / 2, b[:, 1] + b[:, 3] / 2, 1.25 * b[:, 2:].max(1)
    cam = z["camera"][:2].astype(np.float64)
    v = z["vertices"][:2][:, np.unique(faces)].astype(np.float64)
    u = cx[:, None] + side[:, None] / 2 * cam[:, None, 0] * (v[..., 0] + cam[:, None, 1])
    w = cy[:, None] + side[:, None] / 2 * cam[:, None, 0] * (v[..., 1] + cam[:, None, 2])
    assert u.min() - 1 <= xs.min() and xs.max() <= u.max() + 1 and w.min() - 1 <= ys.min() and ys.max() <= w.max() + 1
    # ... exactly where the renderer's silhouettes through those image cameras are
    from synth.render.crops import render_silhouettes

    s_img = cam[:, 0] * side / 2
    cams = np.stack([s_img, cam[:, 1] + cx / s_img, cam[:, 2] + cy / s_img], 1)
    sil = render_silhouettes(z["vertices"][:2], faces, cams, p["image_size"]).any(0)
    painted = png.max(-1) > 30
    assert (painted & sil).sum() / (painted | sil).sum() > 0.98


def test_bad_input_is_one_line_exit_2(trained, tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps([{"image_id": 1, "keypoints": [1.0] * 50}]))
    r = cli("predict", trained["weights"], "--keypoints", bad, "--out", tmp_path / "o")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().count("\n") == 0 and f"{bad}: [0].keypoints: expected 51 numbers" in r.stderr
    from tools.cli import main

    assert main(["predict", str(trained["weights"]), "--keypoints", str(bad), "--out", str(tmp_path / "o"),
                 "--overlays"]) == 2
    assert "--overlays needs --images" in capsys.readouterr().err


def test_default_checkpoint(trained, tmp_path, monkeypatch, capsys):
    import train.engine.checkpoint as ck
    from tools.cli import main

    ann = write_coco_annotations(tmp_path / "ann.json", trained["persons"])
    monkeypatch.setattr(ck, "DEFAULT_CHECKPOINT", tmp_path / "missing" / "default.pt")
    assert main(["predict", "--keypoints", str(ann), "--out", str(tmp_path / "x")]) == 2
    assert "no default checkpoint in this installation" in capsys.readouterr().err
    assert main(["eval", str(tmp_path / "h36m.npz"), "--protocol", "h36m-p1"]) == 2
    assert "no default checkpoint" in capsys.readouterr().err
    monkeypatch.setattr(ck, "DEFAULT_CHECKPOINT", trained["weights"])
    assert main(["predict", "default", "--keypoints", str(ann), "--out", str(tmp_path / "d"), "--quiet"]) == 0
    assert "predicted 6 persons" in capsys.readouterr().out


def test_image_branch_runs_fused(trained, tmp_path, capsys):
    """A full-model checkpoint with --images: the npz holds 0.5 (keypoint branch + image branch)."""
    from train.data.images import crop_square, read_image, to_network
    from train.engine.checkpoint import save_checkpoint
    from train.tasks.spec import build_task

    spec = model_spec_for({"name": "small", "body_model": trained["body"],
                           "xformer": dict(TINY_NET, decoder_channels=[16, 16, 16])})
    torch.manual_seed(0)
    task = build_task(spec)
    ck = save_checkpoint(tmp_path / "small.pt", {"model": task.model.state_dict(), "model_spec": spec, "step": 0,
                                                 "config": {"data": {"image_size": 64}}})
    p = trained["persons"]
    rng = np.random.default_rng(0)
    images = tmp_path / "img"
    images.mkdir()
    for i in sorted(set(p["image_id"].tolist())):
        cv2 = pytest.importorskip("cv2")
        cv2.imwrite(str(images / f"{i:012d}.png"), rng.integers(0, 255, (*p["image_size"], 3), dtype=np.uint8))
    ann = write_coco_annotations(tmp_path / "ann.json", p)
    r, fused = _predict(ck, ann, tmp_path / "f", "--images", images, capsys=capsys)
    assert "fused (keypoints + image)" in r.out
    _, kp_only = _predict(ck, ann, tmp_path / "k", capsys=capsys)
    # the same forward in-process, from the crops the COCO rule gives
    b = p["bbox"]
    side = 1.25 * b[:, 2:].max(1)
    crops = np.stack([to_network(crop_square(read_image(images / f"{i:012d}.png"), x + w / 2, y + h / 2, s, 64))
                      for i, (x, y, w, h), s in zip(p["image_id"], b, side)])
    kin = np.concatenate([(p["keypoints"][..., :2] - (b[:, None, :2] + b[:, None, 2:] / 2)) / (side[:, None, None] / 2),
                          np.ones((N, 17, 1))], -1).astype(np.float32)
    task.model.eval()
    with torch.no_grad():
        out = task.model(torch.from_numpy(crops), keypoints=torch.from_numpy(kin[..., :2]),
                         keypoint_confidence=torch.from_numpy(kin[..., 2]), has_image=torch.ones(N, dtype=torch.bool))
        alone = task.model(keypoints=torch.from_numpy(kin[..., :2]), keypoint_confidence=torch.from_numpy(kin[..., 2]))
    # the body model is fitted to the joints and the 1st coarse level of the fused mesh; the network's
    # full mesh, read at that level's vertices (up-sampling keeps them), is an independent route to it
    from train.predict.body_params import coarse_root_weights
    from train.predict.persons import body_fitter, recenter

    fitter = body_fitter(task)
    idx = task.hierarchy.select_full[fitter.level]
    root_w = coarse_root_weights(task.hierarchy, task.assets.joint_regressor[task.root_index].numpy(), fitter.level)
    for o, got in ((out, fused), (alone, kp_only)):
        j, v, _ = recenter(o.joints.numpy(), o.vertices[:, idx].numpy(), o.camera.numpy(), task.root_index, root_w)
        want = fitter.pose_body(fitter.fit(j, v))
        np.testing.assert_allclose(got["pose"], want.pose, atol=1e-4)
        np.testing.assert_allclose(got["vertices"], want.vertices, atol=1e-4)
    assert np.abs(fused["vertices"] - kp_only["vertices"]).max() > 1e-3


def test_network_input_carries_the_detector_score():
    """A detector's score reaches the network as the keypoint's confidence (capped at 1; 0 when not kept)."""
    from train.data.crop import crop_from_box
    from train.predict.persons import network_input
    kp = np.zeros((1, 17, 3))
    kp[0, :, :2] = np.arange(34).reshape(17, 2) + 100.0
    kp[0, :, 2] = np.linspace(0.05, 1.3, 17)
    kept = kp[..., 2] >= 0.3
    x = network_input(kp, kept, crop_from_box(np.array([[90.0, 90.0, 60.0, 60.0]])))
    np.testing.assert_allclose(x[..., 2], np.where(kept, np.minimum(kp[..., 2], 1.0), 0.0), rtol=1e-6)
    assert (x[~kept] == 0).all() and (x[kept][:, :2] != 0).any()
