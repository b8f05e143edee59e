"""Files next to ``predictions.npz``: one mesh per person, one overlay PNG per image.

* meshes (trimesh; OBJ or GLB): the predicted vertices as stored in
  ``predictions.npz`` (camera frame: x right, y down, z forward, root at the origin;
  the default) or, with ``up="y"``, turned by 180 degrees about x for viewers that
  expect y up (x right, y up, z towards the camera), and the body model's faces,
  ``meshes/<image>_<person>.<ext>``;
* overlays: every person's mesh rendered into the image by the project's renderer
  (``synth.render``, orthographic, so the camera of the crop becomes a camera of the
  image: ``SquareCrop.camera_to_pixels``) and blended over it, the input and the
  re-projected 2D keypoints drawn over it with a legend (:mod:`train.predict.overlay_drawing`),
  and with ``side_view`` a second panel of the meshes turned by 90 degrees about the
  vertical axis, ``overlays/<image>.png``; persons with the larger scale (nearer) are
  drawn last.

Every file is written atomically.
"""
from __future__ import annotations

import re
from collections import OrderedDict
from pathlib import Path
from typing import Dict, List, Tuple

import numpy as np

from synth.atomic_io import write_atomic
from train.data.crop import crop_from_box

__all__ = ["file_label", "persons_rows", "write_meshes", "write_overlays", "overlay_image", "overlay_keypoints",
           "MESH_FRAMES"]

_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def file_label(image_id) -> str:
    """A file-name-safe label of an image id."""
    return _UNSAFE.sub("_", str(image_id)).strip("._") or "image"


#: mesh frames: camera (as predicted) and y up (Rx(180 deg): y and z flip, a proper rotation)
MESH_FRAMES = {"camera": np.array([1.0, 1.0, 1.0], np.float32), "y": np.array([1.0, -1.0, -1.0], np.float32)}


def persons_rows(preds, persons) -> np.ndarray:
    """(N,) row of the :class:`train.data.keypoint_files.Persons` each prediction came from (image id, person)."""
    where = {(str(i), int(p)): r for r, (i, p) in enumerate(zip(persons.image_id, persons.person))}
    return np.asarray([where[(str(i), int(p))] for i, p in zip(preds.image_id.tolist(), preds.person)], np.int64)


def write_meshes(preds, faces: np.ndarray, out_dir, fmt: str = "obj", up: str = "camera") -> List[Path]:
    import trimesh

    if fmt not in ("obj", "glb"):
        raise ValueError(f"mesh format must be obj or glb, got {fmt!r}")
    if up not in MESH_FRAMES:
        raise ValueError(f"mesh frame must be one of {', '.join(MESH_FRAMES)}, got {up!r}")
    out_dir = Path(out_dir)
    paths = []
    for i in range(len(preds)):
        mesh = trimesh.Trimesh(preds.vertices[i] * MESH_FRAMES[up], faces, process=False)
        path = out_dir / f"{file_label(preds.image_id[i])}_{int(preds.person[i]):02d}.{fmt}"
        write_atomic(path, mesh.export(file_type=fmt))
        paths.append(path)
    return paths


def overlay_image(image: np.ndarray, vertices: np.ndarray, faces: np.ndarray, cameras_px: np.ndarray,
                  alpha: float = 0.8) -> np.ndarray:
    """(H, W, 3) uint8 RGB, (P, V, 3), (F, 3), (P, 3) image-pixel cameras -> the image with the meshes over it."""
    from synth.render.crops import render_shaded, render_silhouettes

    h, w = image.shape[:2]
    out = image.astype(np.float32)
    for p in np.argsort(cameras_px[:, 0], kind="stable"):  # small scale = far: drawn first
        v, cam = vertices[p:p + 1], cameras_px[p:p + 1]
        shaded = render_shaded(v, faces, cam, (h, w))[0].astype(np.float32)
        mask = render_silhouettes(v, faces, cam, (h, w))[0]
        out[mask] = (1 - alpha) * out[mask] + alpha * shaded[mask]
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


def overlay_keypoints(image: np.ndarray, inputs: np.ndarray, model: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8, (P, K, 3) input keypoints (x, y, confidence), (P, K, 2) re-projected -> a copy drawn on."""
    from train.predict.overlay_drawing import INPUT_COLOR, MODEL_COLOR, draw_keypoints, draw_legend

    out = image
    for p in range(len(inputs)):
        out = draw_keypoints(out, model[p], np.isfinite(model[p]).all(1), MODEL_COLOR, "cross")
    for p in range(len(inputs)):  # inputs on top: every one of them stays visible
        out = draw_keypoints(out, inputs[p, :, :2], inputs[p, :, 2] > 0, INPUT_COLOR, "dot")
    return draw_legend(out, [("input 2D keypoints", INPUT_COLOR), ("model, re-projected", MODEL_COLOR)])


def write_overlays(preds, persons, faces: np.ndarray, images, out_dir, box_scale: float, keypoints: bool = True,
                   side_view: bool = False) -> Tuple[List[Path], List[Tuple[str, str]]]:
    """One PNG per image with predicted persons; returns (written, [(image label, reason)])."""
    import cv2

    from train.data.images import read_image

    out_dir = Path(out_dir)
    files = {}
    for iid, f in zip(persons.image_id, persons.image_file):
        files.setdefault(str(iid), f)
    groups: Dict[str, List[int]] = OrderedDict()
    for i, iid in enumerate(preds.image_id.tolist()):
        groups.setdefault(iid, []).append(i)
    crops = crop_from_box(preds.bbox, box_scale)
    cams = crops.camera_to_pixels(preds.camera)
    inputs = persons.keypoints[persons_rows(preds, persons)]
    written, failed = [], []
    for iid, rows in groups.items():
        label = file_label(iid)
        path = images.find(iid, files.get(str(iid), ""))
        if path is None:
            failed.append((label, "image not found"))
            continue
        try:
            img = read_image(path)
        except OSError as e:
            failed.append((label, str(e)))
            continue
        rows = np.asarray(rows)
        rgb = overlay_image(img, preds.vertices[rows], faces, cams[rows])
        if keypoints:
            rgb = overlay_keypoints(rgb, inputs[rows], preds.keypoints_2d[rows])
        if side_view:
            from train.predict.overlay_drawing import side_panel

            rgb = np.concatenate([rgb, side_panel(preds.vertices[rows], faces, cams[rows], img.shape[:2])], axis=1)
        ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        if not ok:
            failed.append((label, "PNG encoding failed"))
            continue
        written.append(write_atomic(out_dir / f"{label}.png", buf.tobytes()))
    return written, failed
