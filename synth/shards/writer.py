"""The HDF5 keypoint-shard writer: one shard under a temporary name, published complete.

The schema is ``synth.shards.schema`` (docs/shard_format.md). Layout choice: arrays of at
least ``CHUNK_MIN_BYTES`` per sample (vertices, silhouettes, images) are stored one
sample per chunk, which keeps random reads
fast (measured: 5-6k random reads/s cold, 29k warm; chunks of 8-32 samples were 10-40x
slower); the small per-sample arrays (keypoints, pose, camera,
...) are stored contiguously: chunking them per sample costs ~3.5 us and ~70 bytes
per sample and dataset to write (it halved joints-only generation here), while a
reader loads each of them whole, once per shard (``ShardDataset`` does).
"""
import os
import threading
from typing import Dict, Optional, Sequence, Tuple, Union

import numpy as np

from ..atomic_io import fsync_file_into, publish, temp_path
from .masks import packed_width
from .schema import DATASETS, PathLike, expected_shape

CHUNK_MIN_BYTES = 1024


def storage_array(arr: np.ndarray, dtype: Union[str, np.dtype], out: Optional[np.ndarray] = None) -> np.ndarray:
    """``arr`` in the stored dtype. float32 -> float16 goes through OpenCV when it is installed:
    the same round-to-nearest-even bits as numpy's cast (which has no vector path), ~7x faster.
    ``out``: a C-contiguous array of ``arr``'s shape in ``dtype`` that a float16 rounding is
    written into (a writer converting chunk after chunk reuses one, without page faults)."""
    dtype = np.dtype(dtype)
    if dtype == np.float16 and arr.dtype == np.float32 and arr.size:
        if out is not None and (out.shape != arr.shape or out.dtype != dtype or not out.flags.c_contiguous):
            raise ValueError(f"out should be a C-contiguous {arr.shape} float16 array, found {out.shape} {out.dtype}")
        try:
            import cv2
        except ImportError:
            if out is None:
                return arr.astype(dtype)
            np.copyto(out, arr, casting="unsafe")  # the same cast as astype
            return out
        flat = np.ascontiguousarray(arr).reshape(len(arr), -1)  # 2-D: one channel, whatever the shape
        if out is None:
            return cv2.multiply(flat, 1.0, dtype=cv2.CV_16F).reshape(arr.shape)
        dst = out.reshape(flat.shape)
        res = cv2.multiply(flat, 1.0, dst=dst, dtype=cv2.CV_16F)
        if res is not dst and not np.shares_memory(res, dst):  # OpenCV allocated anyway: keep its result
            return res.reshape(arr.shape)
        return out
    return arr.astype(dtype, copy=False)


class ShardWriter:
    """Write one shard under a temporary name; ``close`` fsyncs and renames it into place.

    A shard at its final name is therefore always complete: a kill at any moment
    leaves at most a ``*.tmp-HOST-PID`` file, which the next run removes.
    """

    def __init__(self, path: PathLike, attrs: Dict[str, object], num_samples: int, num_keypoints: int,
                 sources: Sequence[str], vertices: Optional[Tuple[str, int]] = None,
                 silhouette: Optional[Tuple[int, int]] = None, images: bool = False) -> None:
        import h5py
        self.path = str(path)
        self.tmp = temp_path(self.path)
        self.n = int(num_samples)
        self.sha256 = None  # set by close()
        self.buffers = {}  # contiguous datasets are filled in memory and written once, at close
        self.raw_chunks = set()  # one unfiltered chunk per sample: written as raw bytes
        self._stages = {}  # dataset -> reused float16 staging array of the raw chunk writes
        self._behind = None  # the background fsync of what is written so far
        self._sync_errors = []
        # libver v110: a fixed, modern file layout (so the bytes do not depend on the h5py default)
        self.f = h5py.File(self.tmp, "w", libver=("v110", "v110"))
        for k, v in attrs.items():
            self.f.attrs[k] = v
        for name, (dtype, _) in DATASETS.items():
            self._create(name, dtype, expected_shape(name, self.n, num_keypoints)[1:])
        if vertices is not None:  # (dtype, V)
            self._create("vertices", vertices[0], (vertices[1], 3))
        if silhouette is not None:  # (H, W)
            H, W = silhouette
            self._create("silhouette", "uint8", (H, packed_width(W)), compression="gzip")
        if images:
            self.f.create_dataset("images", (self.n,), dtype=h5py.vlen_dtype(np.uint8), chunks=(1,), track_times=False)
            self._create("keypoint_visibility", "uint8", (num_keypoints,))
        self.f.create_dataset("sources", data=np.array(sources, dtype=object), dtype=h5py.string_dtype(),
                              track_times=False)

    def _create(self, name, dtype, tail, compression=None):
        per_sample = int(np.dtype(dtype).itemsize * np.prod(tail, dtype=np.int64))
        chunks = (1,) + tail if per_sample >= CHUNK_MIN_BYTES or compression else None
        # track_times=False: no timestamps in the file, so equal data gives equal bytes
        self.f.create_dataset(name, (self.n,) + tail, dtype=dtype, chunks=chunks, compression=compression,
                              track_times=False)
        if chunks is None:
            self.buffers[name] = np.zeros((self.n,) + tail, dtype)
        elif compression is None:
            self.raw_chunks.add(name)

    def write(self, start: int, arrays: Dict[str, np.ndarray]) -> None:
        """Samples ``start .. start + n`` of each named dataset ((n, ...) arrays; "images": JPEG bytes)."""
        for name, arr in arrays.items():
            if name == "images":
                ds = self.f["images"]
                for i, b in enumerate(arr):
                    ds[start + i] = np.frombuffer(b, np.uint8)
            elif name in self.buffers:
                self.buffers[name][start:start + len(arr)] = arr
            elif name in self.raw_chunks:
                self._write_raw_chunks(self.f[name], start, arr)
                self._sync_behind()
            else:
                ds = self.f[name]
                ds[start:start + len(arr)] = storage_array(np.asarray(arr), ds.dtype)

    def _write_raw_chunks(self, ds, start, arr):
        """Each sample's bytes straight into its chunk: the file is the one h5py's slicing writes
        (same chunk order, same places), without the selection machinery per chunk. A float16
        rounding goes through one staging array per dataset, reused by every write."""
        arr = np.asarray(arr)
        stage = None
        if ds.dtype == np.float16 and arr.dtype == np.float32:
            buf = self._stages.get(ds.name)
            if buf is None or buf.shape[0] < len(arr) or buf.shape[1:] != arr.shape[1:]:
                buf = self._stages[ds.name] = np.empty(arr.shape, np.float16)
            stage = buf[:len(arr)]
        data = np.ascontiguousarray(storage_array(arr, ds.dtype, stage))
        if data.shape[1:] != ds.shape[1:]:
            raise ValueError(f"{ds.name}: samples of shape {ds.shape[1:]} expected, got {data.shape[1:]}")
        zeros = (0,) * (data.ndim - 1)
        for i in range(len(data)):
            ds.id.write_direct_chunk((start + i,) + zeros, data[i])

    def _sync_behind(self):
        """Start pushing what is written so far to the disk, unless that is still under way: the
        disk then works while the next samples are computed, and the fsync at close waits for
        the last part only (large vertex shards are otherwise bound by it)."""
        if self._behind is None or not self._behind.is_alive():
            self._behind = threading.Thread(target=fsync_file_into, args=(self.tmp, self._sync_errors), daemon=True)
            self._behind.start()

    def close(self) -> str:
        """Close, fsync, rename (``synth.atomic_io.publish``). Returns the final path; ``self.sha256``
        is then the file's digest."""
        self.sha256 = publish(self.close_unpublished(), self.path, digest=True)
        return self.path

    def close_unpublished(self) -> str:
        """Close the file and return its temporary path, to be handed to ``synth.atomic_io.publish``: the
        generator's workers return here and their parent publishes, so the final fsync's wait
        for the disk and the sha256 (0.05-0.3 ms per 81 kB sample, depending on the CPU's SHA support)
        overlap the worker's next shard. The background fsync of this file is left running
        (the publishing fsync covers whatever it has not pushed yet); an error it has already
        met is raised here."""
        for name, buf in self.buffers.items():
            self.f[name][...] = buf
        self.f.close()
        if self._sync_errors:
            raise self._sync_errors[0]
        return self.tmp

    def abort(self) -> None:
        try:
            self.f.close()
        except Exception:  # noqa: BLE001 - best effort on an error path
            pass
        if self._behind is not None:
            self._behind.join()
        if os.path.exists(self.tmp):
            os.remove(self.tmp)
