"""Counter-based random numbers: every variate is a pure function of (seed, sample index, slot).

Why not one ``np.random.Generator`` per sample: creating one costs ~15 us, as much
as the whole joints-only sample. A counter-based scheme (SplitMix64 over
``key + slot * golden``) is vectorised over a chunk of samples and, because a
sample's numbers depend only on its own key, the output cannot depend on how
samples are grouped into chunks, shards, workers or array jobs.

A sample's key is ``sample_key(seed, global_index)`` (stored per sample as
``seed`` in the shards); its j-th uniform variate is ``uniform(key, j)``.
"""
import hashlib
from typing import Sequence, Union

import numpy as np

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_MASK63 = np.uint64((1 << 63) - 1)

# Slots (variate offsets) used by the sample recipe; each range is reserved so that
# adding a knob later does not move the numbers of the existing ones.
SLOT_ROTATION = 0      # 3: roll, pitch, yaw
SLOT_JITTER = 8        # 3: scale, shift x, shift y
SLOT_NOISE = 64        # 2K: Gaussian pairs (Box-Muller)
SLOT_OUTLIER = 512     # 3K: outlier flag, then a Gaussian pair
SLOT_DROPOUT = 1024    # K
SLOT_RENDER = 4096     # a seed for the renderer's own Generator
SLOT_DETECTOR = 8192   # the detector-noise recipe (synth.detector_noise): 16 fields of 256 slots

_TAG_SEQUENCE = np.uint64(0x5E0_0E9CE)  # keeps sequence keys apart from sample keys of the same seed


def mix(z: Union[int, np.ndarray]) -> np.ndarray:
    """SplitMix64 finaliser on a uint64 array (any shape, kept; wrapping arithmetic)."""
    z = np.asarray(z, dtype=np.uint64)
    with np.errstate(over="ignore"):
        z = (z ^ (z >> np.uint64(30))) * _M1
        z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


def _u64(x):
    return np.asarray(x, dtype=np.int64).astype(np.uint64) if np.asarray(x).dtype != np.uint64 else np.asarray(x)


def sample_key(seed: int, index: np.ndarray) -> np.ndarray:
    """(N,) int64 keys in [0, 2^63) from a run seed and global sample indices (N,)."""
    with np.errstate(over="ignore"):
        s = mix(np.uint64(int(seed) & ((1 << 64) - 1)) + _GOLDEN)
        k = mix(s + (_u64(index) + np.uint64(1)) * _GOLDEN)
    return (k & _MASK63).astype(np.int64)


def sequence_key(seed: int, names: Sequence[str]) -> np.ndarray:
    """(N,) int64 keys in [0, 2^63) of motion sequences, from a run seed and their names (N,).

    Keyed by name, not by position in the source, so a sequence's numbers do not move when
    other sequences are added, left out or reordered."""
    h = np.array([int.from_bytes(hashlib.blake2b(str(n).encode(), digest_size=8).digest(), "little")
                  for n in names], dtype=np.uint64)
    with np.errstate(over="ignore"):
        s = mix(np.uint64(int(seed) & ((1 << 64) - 1)) + _TAG_SEQUENCE * _GOLDEN)
        k = mix(s ^ mix(h))
    return (k & _MASK63).astype(np.int64)


def bits(key: np.ndarray, slots: Sequence[int]) -> np.ndarray:
    """(N, S) uint64 random words for keys (N,) and slot offsets (S,)."""
    key = _u64(key)[:, None]
    slots = np.asarray(slots, dtype=np.uint64)[None, :]
    with np.errstate(over="ignore"):
        return mix(key + (slots + np.uint64(1)) * _GOLDEN)


def uniform(key: np.ndarray, first_slot: int, count: int) -> np.ndarray:
    """(N, count) float64 uniforms in [0, 1) for keys (N,)."""
    w = bits(key, np.arange(first_slot, first_slot + count))
    return (w >> np.uint64(11)).astype(np.float64) * (1.0 / (1 << 53))


def normal(key: np.ndarray, first_slot: int, count: int) -> np.ndarray:
    """(N, count) standard normals for keys (N,) (Box-Muller on pairs of slots)."""
    u = uniform(key, first_slot, 2 * count)
    u1 = 1.0 - u[:, 0::2]  # in (0, 1]: log is finite
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u[:, 1::2])
