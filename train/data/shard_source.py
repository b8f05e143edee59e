"""MoCap keypoint shards and image shards (``synth.shards``) as training sources.

Both read ``synth.shards.reader.ShardDataset`` (lazy, per-process HDF5 handles, so
DataLoader workers open their own files) and convert one shard sample into a
trainer sample (:mod:`train.data.sample`):

* ``keypoints_2d`` (crop pixels + visibility) -> normalised input, dropped
  keypoints (visibility 0) become (0, 0, 0); ``clean_input`` feeds the exact
  ``keypoints_2d_target`` instead (evaluation "from clean 2D input");
* ``keypoints_2d_target`` -> normalised 2D target, ``camera`` -> the
  normalised weak-perspective camera (x_n = s (X + tx));
* ``joints_3d``, ``keypoints_3d``, ``vertices`` (float16 -> float32) as they are
  (root-relative camera frame, metres);
* image shards add the decoded JPEG crop and the per-keypoint visibility
  codes (``keypoint_visibility`` 0/1/2: targets count where > 0).

At construction every shard is checked (``synth.shards.check.scan``: size and
sha256 against the manifest, HDF5 readable, datasets and shapes, finite inputs;
bad files go to the run's :class:`~train.data.integrity.DataChecks`, or raise
without one), then the metadata is checked against what the network expects
(keypoint count, vertex count, body model), so a mismatch fails at start-up.
A sample that cannot be read later raises
:class:`~train.data.integrity.DataReadError` naming the shard and the sample.
"""
from __future__ import annotations

import warnings
from typing import Dict, Optional

import numpy as np

from .augment import augment_sample
from .images import decode_jpeg, resize, to_network
from .integrity import DataChecks, DataReadError, read_error_message
from .sample import camera_pixels_to_normalized, make_sample, pixels_to_normalized

__all__ = ["MocapSource", "ImageShardSource"]

_FIELDS = ["keypoints_2d", "keypoints_2d_target", "keypoints_3d", "joints_3d", "camera", "source_id",
           "frame_index", "vertices"]


class _ShardSource:
    with_images = False

    def __init__(self, path, name: str = "mocap", augment=None, flip_maps=None, clean_input: bool = False,
                 max_samples: int = 0, expect: Optional[Dict] = None, image_size: int = 224,
                 checks: Optional[DataChecks] = None, where: str = ""):
        from synth.shards.check import format_bad, scan
        from synth.shards.reader import ShardDataset

        fields = _FIELDS + (["images", "keypoint_visibility"] if self.with_images else [])
        self.path, self.name, self.augment, self.flip_maps = str(path), name, augment, flip_maps
        self.clean_input, self.image_size = bool(clean_input), int(image_size)
        required = [f for f in _FIELDS if f != "vertices"] + (["images"] if self.with_images else [])
        found = scan(path, required=required, optional=("vertices", "keypoint_visibility"),
                     sha256=checks.sha256 if checks else "auto")
        if checks is None and found.bad:
            raise ValueError(format_bad(found.bad))
        if checks is not None:
            checks.add(where or f"{name} ({path})", found.bad)
        self.n = 0
        if not found.shards:  # every file bad: DataChecks.finish says so
            self.ds, self.crop_size, self.keypoint_names = None, 0.0, []
            return
        self.ds = ShardDataset([p for p, _ in found.shards], fields=fields)
        self.n = len(self.ds) if not max_samples else min(int(max_samples), len(self.ds))
        attrs = self.ds.attrs
        self.crop_size = float(attrs["crop_size"])
        self.keypoint_names = list(attrs.get("keypoint_names", []))
        self._check(attrs, expect or {})
        self.ds.close()  # the check read one sample: workers must start with no handle open

    def _check(self, attrs, expect):
        k = expect.get("num_keypoints")
        if k and self.keypoint_names and len(self.keypoint_names) != k:
            raise ValueError(f"shards have {len(self.keypoint_names)} keypoints ({attrs.get('keypoint_set')}), "
                             f"the network expects {k}")
        sample = self.ds[0]
        v = expect.get("num_vertices")
        if v and "vertices" in sample and sample["vertices"].shape[0] != v:
            raise ValueError(f"shards hold meshes of {sample['vertices'].shape[0]} vertices "
                             f"(body model {attrs.get('body_model')!r}), the network's body model has {v}")
        if self.with_images and "images" not in sample:
            raise ValueError("not an image shard (no 'images' dataset)")
        sha = expect.get("body_sha256")
        if sha and attrs.get("body_model_sha256") and attrs["body_model_sha256"] != sha:
            warnings.warn(f"{self.path}: shards were generated with body model {attrs.get('body_model')!r} "
                          f"(sha256 {attrs['body_model_sha256'][:12]}), the network uses {expect.get('body_name')!r} "
                          f"(sha256 {sha[:12]}); joints and meshes may not correspond")

    def __len__(self):
        return self.n

    def _convert(self, r) -> Dict:
        w = self.crop_size
        target = pixels_to_normalized(r["keypoints_2d_target"], w)
        if self.clean_input:
            inp = np.concatenate([target, np.ones((target.shape[0], 1), np.float32)], 1)
        else:
            raw = np.asarray(r["keypoints_2d"], np.float32)
            vis = (raw[:, 2:3] > 0).astype(np.float32)
            inp = np.concatenate([pixels_to_normalized(raw[:, :2], w) * vis, raw[:, 2:3] * vis], 1)
        tvis = None
        if "keypoint_visibility" in r:
            tvis = (np.asarray(r["keypoint_visibility"]) > 0).astype(np.float32)
        verts = r.get("vertices")
        return make_sample(
            inp, target, tvis,
            joints_3d=r["joints_3d"], keypoints_3d=r.get("keypoints_3d"),
            vertices=None if verts is None else np.asarray(verts, np.float32),
            camera=camera_pixels_to_normalized(r["camera"], w),
            sequence=f"{self.name}:{r.get('source', '')}",
        )

    def _read(self, index: int):
        """The shard sample, its vertices checked and its image decoded; DataReadError names the file."""
        try:
            r = self.ds[index]
            if "vertices" in r and not np.isfinite(r["vertices"]).all():
                raise ValueError("NaN or inf in vertices")
            image = decode_jpeg(r["images"]) if self.with_images else None
        except (OSError, KeyError, ValueError, RuntimeError, TypeError, IndexError) as e:
            s, i = self.ds.locate(index)
            raise DataReadError(f"{self.ds.shards[s]}: sample {i} (sample {index} of source {self.name!r}) "
                                f"cannot be read: {read_error_message(e)}") from None
        return r, image

    def get(self, index: int, rng: Optional[np.random.Generator] = None) -> Dict:
        r, image = self._read(int(index))
        s = self._convert(r)
        if self.with_images:
            s["image"] = resize(image, self.image_size)
        if rng is not None and self.augment is not None:
            augment_sample(s, self.augment, rng, self.flip_maps, self.crop_size)
        if self.with_images:
            s["image"] = to_network(s["image"])
            s["has_image"] = np.float32(1)
        return s


class MocapSource(_ShardSource):
    """Keypoint-only samples (has_image 0) from MoCap shards.

    Besides ``get``, training reads whole batches through ``get_batch``
    (:mod:`train.data.batched`): arrays in memory, vectorised augmentation.
    ``vertex_index`` (set by the data builder from the task) names the full-mesh
    vertices the loss reads; None reads no vertices.
    """

    vertex_index = None
    _arrays = None

    def get_batch(self, index: np.ndarray, positions: np.ndarray, seed: int) -> Dict:
        """Training samples ``index`` (n,) at stream ``positions`` (n,) as one dict of (n, ...) arrays."""
        from .augment import FlipMaps, is_identity
        from .batched import MocapArrays, augment_batch, draw_batch

        fm = self.flip_maps or FlipMaps()
        if self._arrays is None:
            self._arrays = MocapArrays(self.ds, self.n, self.crop_size, self.clean_input,
                                       self.vertex_index, None if fm.vertices is None else np.asarray(fm.vertices))
        n = len(index)
        draws = None
        if not is_identity(self.augment):
            draws = draw_batch(self.augment, seed, positions, len(self.keypoint_names), self.crop_size)
        b = self._arrays.batch(index, draws.flip if draws is not None else np.zeros(n, bool))
        if draws is not None:
            augment_batch(b, draws, fm.keypoints, fm.joints)
        names = self._arrays.sequence_names
        b["sequence"] = [f"{self.name}:{names[i]}" for i in b.pop("sequence_id")]
        ones = np.ones(n, np.float32)
        b.update(has_image=np.zeros(n, np.float32), has_2d=ones, has_3d=ones.copy(), has_camera=ones.copy())
        return b


class ImageShardSource(_ShardSource):
    """Image + full labels from image shards (``images`` JPEG bytes beside the keypoint sample)."""

    with_images = True
