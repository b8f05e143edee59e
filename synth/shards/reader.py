"""Reading keypoint shards: their attributes, a folder's shard list, and a lazy, fork/spawn-safe dataset."""
import bisect
import json
import os
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from .masks import unpack_masks
from .schema import MANIFEST, PathLike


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
            out["silhouette"] = unpack_masks(out["silhouette"], c["width"])
        sid = c["small"]["source_id"][i] if "source_id" in c["small"] else f["source_id"][i]
        out["source"] = str(c["sources"][sid])
        out["index"] = int(self.offsets[s] + i)
        return out

    def close(self) -> None:
        for f in self._handles.values():
            f.close()
        self._handles, self._cache = {}, {}
