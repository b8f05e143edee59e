"""Mixing sources with explicit weights: a deterministic, resumable, rank-disjoint stream.

The stream is a function of (seed, global position) only:

* every epoch holds ``epoch_samples`` slots; source ``s`` gets
  ``round(w_s / sum(w) * epoch_samples)`` of them (largest remainder, so the
  proportions are exact up to one sample per epoch) and the slots are shuffled
  with a per-epoch RNG;
* the k-th draw of source ``s`` (counted over all epochs) is element
  ``k mod N_s`` of the permutation number ``k // N_s`` of that source, so a
  small source cycles through fresh permutations and a large one is never
  repeated before it is exhausted;
* every sample gets its own augmentation seed ``(seed, position)``, so what a
  sample looks like does not depend on the number of workers or processes.

Position ``p`` of the global stream goes to rank ``p % world_size``; a global
batch of ``B * world`` consecutive positions is therefore the same batch
whatever the number of processes, and ranks never see the same position.
Resuming = restarting the sampler at ``start = steps * global_batch``.
"""
from __future__ import annotations

from collections import OrderedDict
from typing import Iterator, List, Optional, Sequence, Tuple

import numpy as np
from torch.utils.data import Dataset, Sampler

__all__ = ["SampleBatch", "MixturePlan", "MixtureSampler", "SequentialSampler", "MixedDataset", "largest_remainder"]


class SampleBatch(dict):
    """Several samples of one source as (n, ...) arrays (and lists of strings); collate concatenates it."""


def largest_remainder(weights: Sequence[float], total: int) -> np.ndarray:
    w = np.asarray(weights, dtype=np.float64)
    if (w < 0).any() or w.sum() <= 0:
        raise ValueError(f"weights must be >= 0 with a positive sum, got {list(weights)}")
    exact = w / w.sum() * total
    counts = np.floor(exact).astype(np.int64)
    rest = total - counts.sum()
    order = np.argsort(-(exact - counts), kind="stable")
    counts[order[:rest]] += 1
    return counts


class MixturePlan:
    """Which (source, index) fills each global position; see the module docstring."""

    def __init__(self, sizes: Sequence[int], weights: Sequence[float], epoch_samples: int = 0, seed: int = 0):
        self.sizes = [int(n) for n in sizes]
        if not self.sizes or min(self.sizes) < 1:
            raise ValueError(f"every source needs at least one sample, got sizes {self.sizes}")
        if len(weights) != len(self.sizes):
            raise ValueError("one weight per source")
        self.epoch_samples = int(epoch_samples) or int(sum(self.sizes))
        self.seed = int(seed)
        self.counts = largest_remainder(weights, self.epoch_samples)
        self._cache: "OrderedDict[int, Tuple[np.ndarray, np.ndarray]]" = OrderedDict()
        self._perm_cache: "OrderedDict[Tuple[int, int], np.ndarray]" = OrderedDict()

    @property
    def proportions(self) -> np.ndarray:
        return self.counts / self.counts.sum()

    def _perm(self, s: int, block: int) -> np.ndarray:
        key = (s, block)
        p = self._perm_cache.get(key)
        if p is None:
            p = np.random.default_rng([self.seed, 1, s, block]).permutation(self.sizes[s])
            self._perm_cache[key] = p
            while len(self._perm_cache) > 4 * len(self.sizes):
                self._perm_cache.popitem(last=False)
        return p

    def epoch(self, e: int) -> Tuple[np.ndarray, np.ndarray]:
        """(source ids, sample indices), each (epoch_samples,), for epoch ``e``."""
        hit = self._cache.get(e)
        if hit is not None:
            return hit
        slots = np.repeat(np.arange(len(self.sizes)), self.counts)
        src = np.random.default_rng([self.seed, 0, e]).permutation(slots)
        idx = np.empty(self.epoch_samples, np.int64)
        for s, c in enumerate(self.counts):
            if c == 0:
                continue
            k = e * int(c) + np.arange(int(c), dtype=np.int64)
            block, within = np.divmod(k, self.sizes[s])
            vals = np.empty(int(c), np.int64)
            for b in np.unique(block):
                m = block == b
                vals[m] = self._perm(s, int(b))[within[m]]
            idx[src == s] = vals
        self._cache[e] = (src, idx)
        while len(self._cache) > 2:
            self._cache.popitem(last=False)
        return src, idx

    def at(self, position: int) -> Tuple[int, int]:
        e, j = divmod(int(position), self.epoch_samples)
        src, idx = self.epoch(e)
        return int(src[j]), int(idx[j])


class MixtureSampler(Sampler):
    """Yields ``(source, index, position, seed)`` keys for one rank, from global ``start``.

    ``num_samples`` limits this rank's keys (``None`` = endless stream).
    """

    def __init__(self, plan: MixturePlan, rank: int = 0, world_size: int = 1, start: int = 0,
                 num_samples: Optional[int] = None):
        if not 0 <= rank < world_size:
            raise ValueError(f"rank {rank} outside world size {world_size}")
        self.plan, self.rank, self.world_size = plan, int(rank), int(world_size)
        self.start, self.num_samples = int(start), num_samples

    def __iter__(self) -> Iterator[tuple]:
        p = self.start + self.rank
        n = 0
        while self.num_samples is None or n < self.num_samples:
            s, i = self.plan.at(p)
            yield (s, i, p, self.plan.seed)
            p += self.world_size
            n += 1

    def __len__(self) -> int:
        if self.num_samples is None:
            raise TypeError("endless MixtureSampler has no length")
        return self.num_samples


class SequentialSampler(Sampler):
    """Every sample of every source once, in order (validation/evaluation), split over ranks."""

    def __init__(self, sizes: Sequence[int], rank: int = 0, world_size: int = 1, max_per_source: int = 0):
        keys = []
        for s, n in enumerate(sizes):
            m = min(n, max_per_source) if max_per_source else n
            keys += [(s, i, -1, 0) for i in range(m)]
        self.keys = keys[rank::world_size]

    def __iter__(self):
        return iter(self.keys)

    def __len__(self):
        return len(self.keys)


class MixedDataset(Dataset):
    """Map-style dataset over several sources, indexed by the samplers' keys.

    A source is any object with ``__len__`` and ``get(index, rng) -> sample``
    (``rng`` is ``None`` for evaluation: no augmentation).  Sources open their
    files lazily, so a forked worker opens its own handles.
    """

    def __init__(self, sources: List, names: Optional[List[str]] = None, weights: Optional[List[float]] = None):
        self.sources = list(sources)
        self.names = names or [getattr(s, "name", f"source{i}") for i, s in enumerate(self.sources)]
        self.weights = [float(w) for w in weights] if weights is not None else [1.0] * len(self.sources)
        if len(self.weights) != len(self.sources):
            raise ValueError("one weight per source")

    @property
    def sizes(self) -> List[int]:
        return [len(s) for s in self.sources]

    def __len__(self):
        return sum(self.sizes)

    def __getitems__(self, keys):
        """A training batch: sources with ``get_batch`` read their samples in one call
        (one :class:`SampleBatch` each); the others, and evaluation keys, one by one."""
        keys = list(keys)
        srcs = np.fromiter((k[0] for k in keys), np.int64, len(keys))
        if any(k[2] < 0 for k in keys):
            return [self[k] for k in keys]
        items: list = []
        for s in np.unique(srcs):
            sel = [k for k in keys if k[0] == s]
            source = self.sources[int(s)]
            if not hasattr(source, "get_batch"):
                items += [self[k] for k in sel]
                continue
            index = np.fromiter((k[1] for k in sel), np.int64, len(sel))
            pos = np.fromiter((k[2] for k in sel), np.int64, len(sel))
            b = SampleBatch(source.get_batch(index, pos, int(sel[0][3])))
            b["source"] = np.full(len(sel), s, np.int64)
            items.append(b)
        return items

    def __getitem__(self, key):
        s, i, pos, seed = key
        rng = None if pos < 0 else np.random.default_rng([int(seed), 2, int(pos)])
        sample = self.sources[s].get(int(i), rng)
        sample["source"] = np.int64(s)
        if not sample.get("sequence"):
            sample["sequence"] = self.names[s]
        return sample
