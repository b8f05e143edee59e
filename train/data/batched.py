"""Batched reading and augmentation of MoCap shards: the keypoint-only training hot path.

Reading one sample at a time (:meth:`MocapSource.get`) costs about a millisecond
with meshes (an HDF5 chunk and a ``Generator`` per sample), which caps a CPU
run near 1,000 samples/s, below what a lifting network trains at.  The batched
path instead

* reads, once per process, the arrays a run needs into memory
  (:class:`MocapArrays`): the small per-sample arrays of every shard and, of the
  meshes, only the vertices the task's loss reads (``vertex_index``) and their
  mirror images (for flipped samples);
* augments a whole batch with vectorised numpy (:func:`augment_batch`), with the
  same operations as :func:`train.data.augment.augment_sample`;
* draws each sample's random numbers from a counter-based generator
  (:func:`counter_uniform`) keyed by ``(seed, position)`` only, so a sample still
  does not depend on the batch it lands in, the worker count or the number of
  processes, and a resumed run replays the same stream.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence

import numpy as np

from .sample import camera_pixels_to_normalized, pixels_to_normalized

__all__ = ["counter_uniform", "BatchDraws", "draw_batch", "augment_batch", "MocapArrays"]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_STREAMS = {"flip": 1, "scale": 2, "shift": 3, "noise": 4, "dropout": 5}


def _splitmix64(x: np.ndarray) -> np.ndarray:
    """The splitmix64 finaliser, element-wise on a uint64 array (array arithmetic wraps silently)."""
    z = x + _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def counter_uniform(seed: int, positions: np.ndarray, stream: int, width: int = 1) -> np.ndarray:
    """(n,) positions -> (n, width) float64 uniforms in [0, 1), a function of (seed, position, stream, column)."""
    pos = np.asarray(positions, np.int64).astype(np.uint64)
    key = _splitmix64(_splitmix64(np.array([seed], np.uint64)) ^ np.array([stream], np.uint64))
    base = _splitmix64(key ^ _splitmix64(pos))
    cols = np.arange(width, dtype=np.uint64)[None] * np.array([_GOLDEN], np.uint64)
    z = _splitmix64(base[:, None] + cols)
    return (z >> np.uint64(11)).astype(np.float64) * (1.0 / 2.0 ** 53)


@dataclass
class BatchDraws:
    """The random choices of a batch of n samples with K keypoints."""
    flip: np.ndarray      # (n,) bool
    scale: np.ndarray     # (n,) crop scale c
    shift: np.ndarray     # (n, 2) crop shift d, normalised units
    noise: np.ndarray     # (n, K, 2) input noise, normalised units
    dropout: np.ndarray   # (n, K) bool


def draw_batch(aug, seed: int, positions: np.ndarray, num_keypoints: int, crop_size: float) -> BatchDraws:
    """The augmentation choices of the samples at ``positions`` (n,) of the stream of ``seed``."""
    n, k = len(positions), int(num_keypoints)
    flip = counter_uniform(seed, positions, _STREAMS["flip"])[:, 0] < aug.flip_prob
    if aug.scale_max > aug.scale_min:
        u = counter_uniform(seed, positions, _STREAMS["scale"])[:, 0]
        scale = aug.scale_min + (aug.scale_max - aug.scale_min) * u
    else:
        scale = np.full(n, float(aug.scale_min))
    if aug.shift_px > 0:
        u = counter_uniform(seed, positions, _STREAMS["shift"], 2)
        shift = (2.0 * u - 1.0) * aug.shift_px * (2.0 / crop_size)
    else:
        shift = np.zeros((n, 2))
    if aug.noise_px > 0:  # Box-Muller
        u = counter_uniform(seed, positions, _STREAMS["noise"], 4 * k).reshape(n, k, 2, 2)
        r = np.sqrt(-2.0 * np.log1p(-u[..., 0]))
        noise = r * np.cos(2.0 * np.pi * u[..., 1]) * (aug.noise_px * 2.0 / crop_size)
    else:
        noise = np.zeros((n, k, 2))
    if aug.dropout > 0:
        dropout = counter_uniform(seed, positions, _STREAMS["dropout"], k) < aug.dropout
    else:
        dropout = np.zeros((n, k), bool)
    return BatchDraws(flip, scale, shift, noise, dropout)


def augment_batch(b: Dict[str, np.ndarray], d: BatchDraws, keypoint_perm: Optional[Sequence[int]],
                  joint_perm: Optional[Sequence[int]]) -> Dict[str, np.ndarray]:
    """Apply ``d`` to a batch of keypoint samples in place (vertices are flipped by the reader).

    Same operations, in the same order, as :func:`train.data.augment.augment_sample`:
    flip (x -> -x, left/right swap, tx -> -tx), crop similarity on the input, the
    target 2D and the camera, then input noise and dropout.
    """
    f = d.flip
    if f.any():
        for key, perm in (("keypoints_2d", keypoint_perm), ("keypoints_2d_target", keypoint_perm),
                          ("keypoint_visibility", keypoint_perm), ("keypoints_3d", keypoint_perm),
                          ("joints_3d", joint_perm)):
            if key not in b:
                continue
            x = b[key][f]
            if perm is not None:
                x = x[:, perm]
            if x.ndim == 3:
                x[..., 0] *= -1
            b[key][f] = x
        if "camera" in b:
            b["camera"][f, 1] *= -1
    c, sh = d.scale.astype(np.float32), d.shift.astype(np.float32)
    if (c != 1).any() or sh.any():
        kp = b["keypoints_2d"]
        seen = kp[..., 2:3] > 0
        kp[..., :2] = np.where(seen, kp[..., :2] * c[:, None, None] + sh[:, None], kp[..., :2])
        if "keypoints_2d_target" in b:
            b["keypoints_2d_target"] = b["keypoints_2d_target"] * c[:, None, None] + sh[:, None]
        if "camera" in b:
            cam = b["camera"]
            s = cam[:, 0].copy()
            cam[:, 0] = s * c
            cam[:, 1:] = cam[:, 1:] + sh / (c * s)[:, None]
    kp = b["keypoints_2d"]
    if d.noise.any():
        kp[..., :2] = np.where(kp[..., 2:3] > 0, kp[..., :2] + d.noise.astype(np.float32), kp[..., :2])
    if d.dropout.any():
        kp[d.dropout] = 0.0
    return b


def _all_have_vertices(h5py, shards) -> bool:
    for shard in shards:
        with h5py.File(shard, "r") as f:
            if "vertices" not in f:
                return False
    return True


class MocapArrays:
    """The arrays of a MoCap source that training reads, in memory (one copy per process).

    ``vertex_index``: full-mesh indices of the vertices the loss reads (None = no
    vertices); ``vertex_mirror``: the template's mirror map, so flipped samples take
    the mirror images of those vertices.
    """

    def __init__(self, ds, n: int, crop_size: float, clean_input: bool,
                 vertex_index: Optional[np.ndarray] = None, vertex_mirror: Optional[np.ndarray] = None):
        self.n, self.crop_size, self.clean_input = int(n), float(crop_size), bool(clean_input)
        self.vertex_index = None if vertex_index is None else np.asarray(vertex_index, np.int64)
        self.vertex_mirror = vertex_mirror
        self._ds = ds
        self._arrays: Optional[Dict[str, np.ndarray]] = None

    def _load(self) -> Dict[str, np.ndarray]:
        import h5py

        ds, w = self._ds, self.crop_size
        want = ("keypoints_2d", "keypoints_2d_target", "joints_3d", "keypoints_3d", "camera", "source_id")
        parts: Dict[str, List[np.ndarray]] = {k: [] for k in want}
        verts: List[np.ndarray] = []
        cols = None
        if self.vertex_index is not None:
            sel = [self.vertex_index]
            if self.vertex_mirror is not None:
                sel.append(self.vertex_mirror[self.vertex_index])
            cols = np.unique(np.concatenate(sel))
            self._pos = np.searchsorted(cols, self.vertex_index)
            self._pos_mirror = (None if self.vertex_mirror is None
                                else np.searchsorted(cols, self.vertex_mirror[self.vertex_index]))
        self.sequence_names: List[str] = []
        if cols is not None and not _all_have_vertices(h5py, ds.shards):
            cols = None  # joints-only shards (`vertices=none`): the samples carry no mesh
        left = self.n
        for shard in ds.shards:
            if left <= 0:
                break
            try:
                m = self._read_shard(h5py, shard, left, want, parts, verts, cols)
            except (OSError, KeyError, ValueError, RuntimeError, TypeError, IndexError) as e:
                from .integrity import DataReadError, read_error_message

                raise DataReadError(f"{shard}: cannot be read: {read_error_message(e)}") from None
            left -= m
        raw = {k: np.concatenate(v) for k, v in parts.items() if v}
        out = {
            "keypoints_2d_raw": raw["keypoints_2d"].astype(np.float32),
            "keypoints_2d_target": pixels_to_normalized(raw["keypoints_2d_target"][..., :2], w),
            "joints_3d": raw["joints_3d"].astype(np.float32),
            "camera": camera_pixels_to_normalized(raw["camera"], w),
            "source_id": raw["source_id"],
        }
        if "keypoints_3d" in raw:
            out["keypoints_3d"] = raw["keypoints_3d"].astype(np.float32)
        if verts:
            out["vertices"] = np.ascontiguousarray(np.concatenate(verts))  # float16 as stored
        return out

    def _read_shard(self, h5py, shard, left, want, parts, verts, cols) -> int:
        """Append the first ``left`` samples of ``shard`` to ``parts`` / ``verts``; their count."""
        with h5py.File(shard, "r") as f:
            m = min(int(f["keypoints_2d"].shape[0]), left)
            for k in want:
                if k in f:
                    parts[k].append(f[k][:m])
            offset = len(self.sequence_names)
            parts["source_id"][-1] = parts["source_id"][-1].astype(np.int64) + offset
            self.sequence_names += [str(s) for s in f["sources"].asstr()[()]]
            if cols is not None:
                v = f["vertices"]
                for a in range(0, m, 256):
                    block = v[a:min(a + 256, m)][:, cols]
                    if not np.isfinite(block).all():
                        raise ValueError(f"NaN or inf in vertices of samples {a}-{min(a + 256, m) - 1}")
                    verts.append(block)
        return m

    def batch(self, index: np.ndarray, flip: np.ndarray) -> Dict[str, np.ndarray]:
        """Samples ``index`` (n,) as a batch of arrays, vertices already mirrored where ``flip``."""
        if self._arrays is None:
            self._arrays = self._load()
        a, idx = self._arrays, np.asarray(index, np.int64)
        tgt = a["keypoints_2d_target"][idx]
        if self.clean_input:
            inp = np.concatenate([tgt, np.ones(tgt.shape[:2] + (1,), np.float32)], -1)
        else:
            raw = a["keypoints_2d_raw"][idx]
            vis = (raw[..., 2:3] > 0).astype(np.float32)
            inp = np.concatenate([pixels_to_normalized(raw[..., :2], self.crop_size) * vis, raw[..., 2:3] * vis], -1)
        n, k = inp.shape[:2]
        b = {"keypoints_2d": inp, "keypoints_2d_target": tgt, "keypoint_visibility": np.ones((n, k), np.float32),
             "joints_3d": a["joints_3d"][idx], "camera": a["camera"][idx]}
        if "keypoints_3d" in a:
            b["keypoints_3d"] = a["keypoints_3d"][idx]
        has_v = np.zeros(n, np.float32)
        if "vertices" in a:
            v = a["vertices"][idx][:, self._pos].astype(np.float32)
            has_v[:] = 1
            if flip.any():
                if self._pos_mirror is None:  # asymmetric template: flipped rows carry no mesh
                    v[flip] = 0
                    has_v[flip] = 0
                else:
                    vf = a["vertices"][idx[flip]][:, self._pos_mirror].astype(np.float32)
                    vf[..., 0] *= -1
                    v[flip] = vf
            b["vertices"] = v
        b["has_vertices"] = has_v
        b["sequence_id"] = a["source_id"][idx]
        return b
