"""HDF5 keypoint shards: the schema, an atomic writer and a lazy, fork/spawn-safe reader.

The schema is documented in docs/shard_format.md (the trainer and the renderer read it).
Layout choice: arrays of at least ``CHUNK_MIN_BYTES`` per sample (vertices,
silhouettes, images) are stored one sample per chunk, which keeps random reads
fast (measured: 5-6k random reads/s cold, 29k warm; chunks of 8-32 samples were 10-40x
slower); the small per-sample arrays (keypoints, pose, camera,
...) are stored contiguously: chunking them per sample costs ~3.5 us and ~70 bytes
per sample and dataset to write (it halved joints-only generation here), while a
reader loads each of them whole, once per shard (``ShardDataset`` does).
"""
import bisect
import json
import os
import threading
from typing import Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from .atomic_io import fsync_file_into, publish, temp_path

#: a file or folder name
PathLike = Union[str, "os.PathLike[str]"]

SCHEMA_VERSION = 1
FORMAT = "xformer-mocap/keypoint-shard"
SHARD_PATTERN = "shard-{:05d}.h5"
CHUNK_MIN_BYTES = 1024
MANIFEST = "manifest.json"
GENDER_CODES = {"neutral": 0, "male": 1, "female": 2}  # the stored ``gender`` int8 codes

# name -> (dtype, shape after N; "K" keypoints, "V" vertices, "H"/"W8" mask rows/bytes)
DATASETS = {
    "keypoints_2d": ("float32", ("K", 3)),
    "keypoints_2d_target": ("float32", ("K", 2)),
    "keypoints_3d": ("float32", ("K", 3)),
    "joints_3d": ("float32", (24, 3)),
    "camera": ("float32", (3,)),
    "pose": ("float32", (72,)),
    "betas": ("float32", (10,)),
    "global_rotation": ("float32", (3,)),
    "trans": ("float32", (3,)),
    "source_id": ("int32", ()),
    "frame_index": ("int32", ()),
    "seed": ("int64", ()),
    "gender": ("int8", ()),
}
OPTIONAL = {
    "vertices": ("float16|float32", ("V", 3)),
    "silhouette": ("uint8", ("H", "W8")),
    "images": ("vlen uint8", ()),
    "keypoint_visibility": ("uint8", ("K",)),   # image shards: COCO codes 0/1/2 (docs/image_shards.md)
}
REQUIRED_ATTRS = ("schema_version", "format", "package_version", "body_model", "body_model_sha256", "keypoint_set",
                  "keypoint_names", "joint_names", "crop_size", "config", "config_hash", "plan_hash", "seed",
                  "shard_index", "num_shards", "first_sample", "num_samples", "total_samples")


def shard_name(index: int) -> str:
    return SHARD_PATTERN.format(index)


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
        shapes = {"K": num_keypoints}
        for name, (dtype, tail) in DATASETS.items():
            self._create(name, dtype, tuple(shapes.get(t, t) for t in tail))
        if vertices is not None:  # (dtype, V)
            self._create("vertices", vertices[0], (vertices[1], 3))
        if silhouette is not None:  # (H, W)
            H, W = silhouette
            self._create("silhouette", "uint8", (H, -(-W // 8)), compression="gzip")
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


def read_attrs(path: PathLike) -> Dict[str, object]:
    """The attributes of a shard as plain Python values (strings decoded, JSON parsed)."""
    import h5py
    with h5py.File(path, "r") as f:
        return _attrs(f)


def _attrs(f):
    out = {}
    for k, v in f.attrs.items():
        if isinstance(v, bytes):
            v = v.decode()
        elif isinstance(v, np.ndarray):
            v = [x.decode() if isinstance(x, bytes) else x for x in v.tolist()]
        elif isinstance(v, np.generic):
            v = v.item()
        out[k] = v
    for k in ("config", "body_models"):
        if isinstance(out.get(k), str):
            out[k] = json.loads(out[k])
    return out


def list_shards(path: PathLike) -> List[Tuple[str, Optional[int]]]:
    """Shard files of a directory (in manifest order when there is one), a single file, or a list."""
    if isinstance(path, (list, tuple)):
        out = []
        for p in path:
            out += list_shards(p)
        return out
    path = str(path)
    if os.path.isdir(path):
        man = os.path.join(path, MANIFEST)
        if os.path.exists(man):
            with open(man) as f:
                m = json.load(f)
            return [(os.path.join(path, s["file"]), int(s["num_samples"])) for s in m["shards"]]
        names = sorted(n for n in os.listdir(path) if n.startswith("shard-") and n.endswith(".h5"))
        return [(os.path.join(path, n), None) for n in names]
    return [(path, None)]


def unpack_silhouette(packed: np.ndarray, width: int) -> np.ndarray:
    """(..., H, ceil(W/8)) uint8 bit-packed along the width -> (..., H, W) bool."""
    return np.unpackbits(packed, axis=-1, count=width).astype(bool)


class ShardDataset:
    """Samples of one or more shards, as a map-style dataset (torch ``DataLoader`` compatible).

    No torch import, and no HDF5 handle is opened in ``__init__`` beyond reading sample
    counts: files open lazily in whichever process reads (each DataLoader worker opens
    its own; handles are dropped when pickled, so spawn/forkserver work). The small
    per-sample arrays of a shard are read whole on first use and kept in memory.

    ``ds[i]`` is a dict of numpy arrays named as the datasets (one sample), plus
    ``source`` (the sequence name) and ``index`` (the global sample index);
    ``silhouette`` is unpacked to (H, W) bool; ``images`` are raw JPEG bytes (uint8).
    """

    def __init__(self, path: PathLike, fields: Optional[Sequence[str]] = None, max_open: int = 16,
                 unpack: bool = True) -> None:
        self.shards = []
        counts = []
        for p, n in list_shards(path):
            if n is None:
                n = int(read_attrs(p)["num_samples"])
            self.shards.append(p)
            counts.append(n)
        if not self.shards:
            raise FileNotFoundError(f"{path}: no shards found")
        self.offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self.fields = None if fields is None else list(fields)
        self.max_open = int(max_open)
        self.unpack = unpack
        self._handles = {}
        self._cache = {}
        self._pid = None
        self._meta = None

    def __len__(self):
        return int(self.offsets[-1])

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_handles"], state["_cache"], state["_pid"] = {}, {}, None
        return state

    @property
    def attrs(self) -> Dict[str, object]:
        """Attributes of the first shard (keypoint names, crop size, config, ...)."""
        if self._meta is None:
            self._meta = read_attrs(self.shards[0])
        return self._meta

    @property
    def keypoint_names(self) -> List[str]:
        return list(self.attrs["keypoint_names"])

    @property
    def crop_size(self) -> int:
        return int(self.attrs["crop_size"])

    def locate(self, index: int) -> Tuple[int, int]:
        if index < 0:
            index += len(self)
        if not 0 <= index < len(self):
            raise IndexError(f"sample {index} out of range for {len(self)} samples")
        s = bisect.bisect_right(self.offsets, index) - 1
        return s, int(index - self.offsets[s])

    def _open(self, s):
        import h5py
        if self._pid != os.getpid():  # a forked child must not reuse its parent's handles
            self._handles, self._cache, self._pid = {}, {}, os.getpid()
        if s not in self._handles:
            if len(self._handles) >= self.max_open:
                old = next(iter(self._handles))
                self._handles.pop(old).close()
                self._cache.pop(old, None)
            f = h5py.File(self.shards[s], "r")
            self._handles[s] = f
            names = [k for k in f.keys() if k != "sources"]
            self._cache[s] = {
                "fields": [k for k in names if self.fields is None or k in self.fields],
                "small": {k: f[k][()] for k in names if f[k].chunks is None
                          and (self.fields is None or k in self.fields)},
                "sources": f["sources"].asstr()[()],
                "width": int(f.attrs["crop_size"]),
            }
        return self._handles[s], self._cache[s]

    def __getitem__(self, index):
        s, i = self.locate(int(index))
        f, c = self._open(s)
        out = {}
        for k in c["fields"]:
            small = c["small"].get(k)
            out[k] = small[i] if small is not None else f[k][i]
        if self.unpack and "silhouette" in out:
            out["silhouette"] = unpack_silhouette(out["silhouette"], c["width"])
        sid = c["small"]["source_id"][i] if "source_id" in c["small"] else f["source_id"][i]
        out["source"] = str(c["sources"][sid])
        out["index"] = int(self.offsets[s] + i)
        return out

    def close(self) -> None:
        for f in self._handles.values():
            f.close()
        self._handles, self._cache = {}, {}
