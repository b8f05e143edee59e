"""Batched inference on a user's persons: 2D keypoints (and images) in, 3D bodies out.

``predict_persons`` takes the persons chosen by
:func:`train.data.keypoint_files.select_persons`, frames each in the square crop of
its box (:mod:`train.data.crop`, the rule of the COCO source), feeds the
normalised keypoints (missing ones as (0, 0, 0)) to the keypoint branch and, when
images are given and the network has an image branch, the image crops to the
image branch (fused output).  Results per person (:class:`Predictions`):

* ``pose`` (N, 3J) axis-angle (SMPL joint order, the root orientation in the camera frame) and
  ``betas`` (N, S): the body model's parameters, fitted to the network's joints and coarse mesh
  (:mod:`train.predict.body_params`);
* ``joints_3d`` (N, J, 3) and ``vertices`` (N, V, 3): the body model's joints and mesh for that
  pose and those betas, metres, camera frame, pelvis (joint 0) at the origin;
* ``camera`` (N, 3): the weak perspective ``x_n = s (X + tx)``, ``y_n = s (Y + ty)``
  in normalised coordinates of the person's crop (the crop is
  ``crop_from_box(bbox, box_scale)``; ``SquareCrop.camera_to_pixels`` gives it in
  image pixels);
* ``keypoints_2d`` (N, K, 2): the model's K keypoints (its keypoint regressor on the
  predicted mesh) projected through that camera and the crop into image pixels.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import List, Optional, Tuple

import numpy as np
import torch

from synth.atomic_io import atomic_open
from train.data.crop import BOX_SCALE, SquareCrop, crop_from_box
from train.data.keypoint_files import NUM_COCO, Persons, Selection, image_id_array
from train.model import COCO17_NAMES
from train.model.inference import fast_inference
from train.predict.body_params import BodyFitter, coarse_root_weights

__all__ = ["PredictConfig", "Predictions", "network_input", "recenter", "project_keypoints",
           "predict_persons", "PREDICTION_KEYS", "check_predictable", "body_fitter", "fused_level"]

PREDICTION_KEYS = ("image_id", "person", "bbox", "joints_3d", "vertices", "camera", "keypoints_2d", "pose", "betas")


@dataclass
class PredictConfig:
    batch_size: int = 64
    min_keypoints: int = 6            # persons with fewer labelled keypoints are skipped
    keypoint_threshold: float = 0.3   # detector scores below this count as missing (COCO v > 0 always counts)
    min_score: float = 0.0            # persons with a lower score are skipped
    box_from: str = "keypoints"       # keypoints (the training framing) | file (the file's box, else the keypoints')
    box_scale: float = BOX_SCALE      # crop side / longer box side
    progress: bool = True             # tqdm bar when there is more than one batch
    #: the body model fitted to the network's outputs (pose, betas, its mesh); False: the network's own
    #: joints and up-sampled mesh, no parameters (what predict wrote before; benchmarks compare the two)
    body_model: bool = True


@dataclass
class Predictions:
    image_id: np.ndarray      # (N,) int64 or str
    person: np.ndarray        # (N,) int64
    bbox: np.ndarray          # (N, 4) float32 xywh image pixels
    joints_3d: np.ndarray     # (N, J, 3) float32
    vertices: np.ndarray      # (N, V, 3) float32
    camera: np.ndarray        # (N, 3) float32
    keypoints_2d: np.ndarray  # (N, K, 2) float32 image pixels
    pose: Optional[np.ndarray] = None   # (N, 3J) float32 axis-angle, root orientation in the camera frame
    betas: Optional[np.ndarray] = None  # (N, S) float32

    def __len__(self):
        return len(self.person)

    def save(self, path) -> None:
        with atomic_open(path) as f:
            np.savez(f, **{k: getattr(self, k) for k in PREDICTION_KEYS if getattr(self, k) is not None})


def check_predictable(task) -> None:
    """The network must output a mesh and a camera and read COCO-17 keypoints."""
    assets = getattr(task, "assets", None)
    if assets is None or getattr(assets, "keypoint_regressor", None) is None:
        kind = (getattr(task, "spec", {}) or {}).get("kind", type(task).__name__)
        raise ValueError(f"this checkpoint ({kind}) predicts no mesh and camera; predict needs an XFormer checkpoint")
    names = list(assets.keypoint_names or [])
    if names != list(COCO17_NAMES):
        raise ValueError(f"this checkpoint reads the keypoint set {names[:3]}... ({assets.num_keypoints} keypoints); "
                         "predict's inputs are COCO-17")


def network_input(keypoints: np.ndarray, labelled: np.ndarray, crop: SquareCrop) -> np.ndarray:
    """(B, K, 3) image px + confidence, (B, K) bool, crops (B,) -> (B, K, 3) float32 x_n, y_n, confidence.

    The confidence is the file's own (a detector's score; 1 for labelled annotations), capped
    at 1, as the generator's detector-like inputs carry it; 0 where not ``labelled``."""
    xy = crop.to_normalized(keypoints[..., :2])
    m = labelled.astype(np.float64)
    conf = np.clip(keypoints[..., 2], 0.0, 1.0) * m
    return np.concatenate([xy * m[..., None], conf[..., None]], -1).astype(np.float32)


def recenter(joints: np.ndarray, vertices: np.ndarray, camera: np.ndarray, root: int,
             root_weights: Optional[np.ndarray] = None):
    """Move the pelvis to the origin, keeping the mesh's projection: t' = t + pelvis_xy.

    (B, J, 3), (B, V, 3), (B, 3) -> the same, float32.  ``root_weights`` (V,): the pelvis row of
    the joint regressor; the mesh is centred on its own regressed pelvis and the joints on their
    root joint (the keypoint-branch losses fix the mesh in the camera frame but the joints only
    up to a translation, so the joints' own root is not where the mesh is).  Without it both are
    centred on the root joint.
    """
    rj = joints[:, root:root + 1]
    if root_weights is None:
        rv = rj.astype(np.float64)
    else:  # the pelvis row reads a few vertices: a full-mesh einsum cost more than the network
        cols = np.flatnonzero(root_weights)
        rv = np.einsum("v,bvc->bc", root_weights[cols], vertices[:, cols].astype(np.float64))[:, None]
    cam = camera.astype(np.float64).copy()
    cam[:, 1:] += rv[:, 0, :2]
    # float32 throughout for the mesh: one pass over it instead of a float64 copy and a cast back
    mesh = np.subtract(vertices, rv.astype(np.float32), dtype=np.float32)
    return (joints - rj).astype(np.float32), mesh, cam.astype(np.float32)


def project_keypoints(vertices: np.ndarray, camera: np.ndarray, keypoint_regressor: np.ndarray,
                      crop: SquareCrop) -> np.ndarray:
    """(B, V, 3), (B, 3), (K, V), crops (B,) -> (B, K, 2) image pixels through the weak perspective."""
    cols = np.flatnonzero(np.any(keypoint_regressor != 0, axis=0))  # a regressor reads few vertices
    k3 = np.matmul(keypoint_regressor[:, cols], vertices[:, cols].astype(np.float64))
    cam = camera.astype(np.float64)
    xn = cam[:, None, :1] * (k3[..., :2] + cam[:, None, 1:])
    return crop.to_pixels(xn)


class _CropReader:
    """Image crops for the image branch; the last image stays decoded (persons of an image are adjacent)."""

    def __init__(self, folder, size: int):
        self.folder, self.size = folder, int(size)
        self._last: Tuple[Optional[str], Optional[np.ndarray]] = (None, None)

    def image(self, path) -> np.ndarray:
        from train.data.images import read_image

        if self._last[0] != str(path):
            self._last = (str(path), read_image(path))
        return self._last[1]

    def crop(self, path, crop: SquareCrop) -> np.ndarray:
        from train.data.images import crop_square, to_network

        img = crop_square(self.image(path), float(crop.cx), float(crop.cy), float(crop.side), self.size)
        return to_network(img)


def _forward(task, model, kp_in: np.ndarray, images: Optional[np.ndarray], level: int):
    batch = {"keypoints_2d": torch.from_numpy(kp_in),
             "has_image": torch.full((len(kp_in),), float(images is not None))}
    if images is not None:
        batch["image"] = torch.from_numpy(np.stack(images))
    device = next(task.model.parameters()).device  # where the caller put the network (--device)
    batch = {k: v.to(device) for k, v in batch.items()}
    with torch.no_grad():
        out = task.forward(model, batch, branch_meshes=False, full_mesh=level == 0)
    mesh = out.vertices if level == 0 else fused_level(out, level, float(task.xcfg.fusion_lambda))
    return out.joints.float().cpu().numpy(), mesh.float().cpu().numpy(), out.camera.float().cpu().numpy()


def fused_level(out, level: int, fusion_lambda: float) -> torch.Tensor:
    """(B, n_level, 3): one coarse level of the fused mesh (the branches blended as the network blends
    its joints and its full mesh, which is linear in the coarse levels); no full mesh is built."""
    kp = out.kp.vertices[level]
    if out.img is None:
        return kp
    w = torch.where(out.has_image, fusion_lambda, 1.0).to(kp.dtype)[:, None, None]
    return torch.lerp(out.img.vertices[level], kp, w)


def predict_persons(task, persons: Persons, sel: Selection, cfg: PredictConfig = PredictConfig(),
                    images=None, image_size: int = 224) -> Tuple[Predictions, List[Tuple[int, str]]]:
    """Predict every selected person; returns (predictions, [(row, reason)] of persons left out).

    ``images``: an :class:`train.data.image_folder.ImageFolder`, used when the network has
    an image branch (persons whose image is missing or unreadable are left out and listed).
    """
    check_predictable(task)
    use_image = images is not None and bool(getattr(getattr(task, "xcfg", None), "use_image", False))
    task.model.eval()
    model = fast_inference(task.model)  # the network's inference form, as its weights are now
    kreg = task.assets.keypoint_regressor.numpy().astype(np.float64)
    root = int(getattr(task, "root_index", 0))
    fitter = body_fitter(task) if cfg.body_model else None
    level = fitter.level if fitter is not None else 0
    root_w = coarse_root_weights(task.hierarchy, task.assets.joint_regressor[root].numpy(), level)
    rows = sel.index
    crops = crop_from_box(sel.bbox, cfg.box_scale)
    kp_in = network_input(persons.keypoints[rows], sel.labelled, crops)
    reader = _CropReader(images, image_size) if use_image else None
    failed: List[Tuple[int, str]] = []
    n, bs = len(rows), max(1, int(cfg.batch_size))
    v_count, j_count = task.assets.num_vertices, task.assets.num_joints
    n_pose, n_betas = (3 * fitter.body.num_joints, fitter.plan.num_betas) if fitter is not None else (0, 0)
    # filled batch by batch (no list of batches concatenated at the end: one copy of the meshes less)
    out = {"keep": np.zeros(n, np.int64), "joints": np.zeros((n, j_count, 3), np.float32),
           "vertices": np.zeros((n, v_count, 3), np.float32), "camera": np.zeros((n, 3), np.float32),
           "kp2d": np.zeros((n, NUM_COCO, 2), np.float32), "pose": np.zeros((n, n_pose), np.float32),
           "betas": np.zeros((n, n_betas), np.float32)}
    done = 0
    bar = None
    if cfg.progress and n > bs:
        from tqdm import tqdm

        bar = tqdm(total=n, unit="person", desc="predict", file=sys.stderr, dynamic_ncols=True, mininterval=1.0)
    for start in range(0, n, bs):
        idx = np.arange(start, min(n, start + bs))
        imgs = None
        if reader is not None:
            idx, imgs = _batch_images(reader, images, persons, rows, crops, idx, failed)
            if len(idx) == 0:
                continue
        j, v, c = _forward(task, model, kp_in[idx], imgs, level)
        j, v, c = recenter(j, v, c, root, root_w)
        got = slice(done, done + len(idx))
        if fitter is not None:
            fit = fitter.pose_body(fitter.fit(j, v))
            c[:, 1:] += fit.pelvis[:, :2]  # the body's pelvis moves to the origin; its projection stays
            j, v = fit.joints, fit.vertices
            out["pose"][got], out["betas"][got] = fit.pose, fit.betas
        out["keep"][got], out["camera"][got] = idx, c
        out["joints"][got], out["vertices"][got] = j, v
        out["kp2d"][got] = project_keypoints(v, c, kreg, crops[idx])
        done += len(idx)
        if bar is not None:
            bar.update(len(idx))
    if bar is not None:
        bar.close()
    keep = out["keep"][:done]
    preds = Predictions(
        image_id=image_id_array([persons.image_id[i] for i in rows[keep]]),
        person=persons.person[rows[keep]].astype(np.int64),
        bbox=sel.bbox[keep].astype(np.float32),
        joints_3d=out["joints"][:done],
        vertices=out["vertices"][:done],
        camera=out["camera"][:done],
        keypoints_2d=out["kp2d"][:done],
        pose=out["pose"][:done] if fitter is not None else None,
        betas=out["betas"][:done] if fitter is not None else None,
    )
    return preds, failed


def body_fitter(task) -> BodyFitter:
    """The task's :class:`train.predict.body_params.BodyFitter`, built once: it fits the coarsest level, the
    network's own vertex tokens (the finer coarse levels are fixed up-samplings of it; measured in
    docs/performance.md, the coarsest gave the better and the faster fit)."""
    fitter = getattr(task, "_body_fitter", None)
    if fitter is None:
        fitter = BodyFitter(task.body, task.hierarchy, level=task.hierarchy.num_levels - 1)
        task._body_fitter = fitter
    return fitter


def _batch_images(reader, folder, persons, rows, crops, idx, failed):
    keep, imgs = [], []
    for i in idx:
        r = int(rows[i])
        path = folder.find(persons.image_id[r], persons.image_file[r])
        if path is None:
            failed.append((r, "image not found"))
            continue
        try:
            imgs.append(reader.crop(path, crops[i]))
        except (OSError, ValueError) as e:
            failed.append((r, f"image unreadable ({e})"))
            continue
        keep.append(i)
    return np.asarray(keep, np.int64), imgs
