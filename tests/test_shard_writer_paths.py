"""The shard writer's fast paths give the bytes of the plain ones: the float16 rounding of
vertices, their raw chunk writes, and the digest hashed during the fsync."""
import hashlib
import os

import h5py
import numpy as np
import pytest

from synth.atomic_io import sha256_file
from synth.shards.writer import ShardWriter, storage_array


def _edge_float32(rng):
    """Random bit patterns (all finite float32 ranges), every float16 value, its neighbours and the ties between."""
    x = rng.integers(0, 2 ** 32, 400_000, dtype=np.uint64).astype(np.uint32).view(np.float32)
    x = x[np.isfinite(x)]
    h = np.arange(2 ** 16, dtype=np.uint32).astype(np.uint16).view(np.float16)
    h = h[np.isfinite(h)].astype(np.float32)
    ties = ((h[:-1].astype(np.float64) + h[1:]) / 2).astype(np.float32)
    special = np.array([0.0, -0.0, 65504, 65519.996, 65520, -65520, 2 ** -24, 2 ** -25, 3 * 2 ** -26, 1e-30],
                       np.float32)
    return np.concatenate([x, h, np.nextafter(h, np.inf), np.nextafter(h, -np.inf), ties, special])


def test_float16_rounding_is_numpys_to_the_bit(rng):
    pytest.importorskip("cv2")
    x = _edge_float32(rng)
    x = x[: len(x) // 6 * 6].reshape(-1, 2, 3)  # a (N, V, 3) array, as vertices come
    with np.errstate(over="ignore"):
        want = x.astype(np.float16)
    got = storage_array(x, np.float16)
    assert got.dtype == np.float16 and got.shape == x.shape
    assert got.view(np.uint16).tobytes() == want.view(np.uint16).tobytes()
    assert storage_array(x, np.float32) is x  # no copy where nothing is converted


def _write(path, verts, dtype, plain):
    """A shard of ``verts``; ``plain``: numpy's cast and h5py's slicing instead of the fast paths."""
    w = ShardWriter(path, {"x": 1}, len(verts), 17, ["seq"], vertices=(dtype, verts.shape[1]))
    if plain:
        w.raw_chunks.clear()
    for c0 in range(0, len(verts), 7):
        v = verts[c0:c0 + 7]
        w.write(c0, {"vertices": v.astype(dtype) if plain else v,
                     "keypoints_3d": np.full((len(v), 17, 3), c0, np.float32)})
    w.close()
    return w.sha256


@pytest.mark.parametrize("dtype", ["float16", "float32"])
def test_vertex_write_and_digest_give_the_plain_bytes(tmp_path, rng, dtype):
    verts = rng.normal(0, 0.4, (30, 500, 3)).astype(np.float32)
    fused = tmp_path / "fused.h5"
    digest = _write(fused, verts, dtype, plain=False)
    _write(tmp_path / "plain.h5", verts, dtype, plain=True)
    assert fused.read_bytes() == (tmp_path / "plain.h5").read_bytes()
    assert digest == sha256_file(fused) == hashlib.sha256(fused.read_bytes()).hexdigest()
    with h5py.File(fused, "r") as f:
        np.testing.assert_array_equal(f["vertices"][()], verts.astype(dtype))
    assert not list(tmp_path.glob("*.tmp-*"))  # renamed into place


def test_file_digest_of_empty_and_small_files(tmp_path):
    for data in (b"", b"x", bytes(range(256)) * 5000):
        p = tmp_path / "f.bin"
        p.write_bytes(data)
        assert sha256_file(p) == hashlib.sha256(data).hexdigest()


def test_an_unpublished_shard_becomes_the_same_file_once_published(tmp_path, rng):
    """The generator's workers close a shard unpublished; the parent's ``synth.atomic_io.publish`` puts it in
    place: the bytes and digest of a plain ``close``, and nothing at the final name before."""
    from synth.atomic_io import publish
    verts = rng.normal(0, 0.4, (9, 300, 3)).astype(np.float32)
    digest = _write(tmp_path / "closed.h5", verts, "float16", plain=False)
    path = tmp_path / "published.h5"
    w = ShardWriter(path, {"x": 1}, len(verts), 17, ["seq"], vertices=("float16", verts.shape[1]))
    for c0 in range(0, len(verts), 7):
        v = verts[c0:c0 + 7]
        w.write(c0, {"vertices": v, "keypoints_3d": np.full((len(v), 17, 3), c0, np.float32)})
    tmp = w.close_unpublished()
    assert not path.exists() and os.path.exists(tmp)
    assert publish(tmp, str(path), digest=True) == digest
    assert path.read_bytes() == (tmp_path / "closed.h5").read_bytes()
    assert not list(tmp_path.glob("*.tmp-*"))


def test_float16_rounding_into_a_reused_array(rng):
    x = _edge_float32(rng)
    x = x[: len(x) // 6 * 6].reshape(-1, 2, 3)
    with np.errstate(over="ignore"):
        want = x.astype(np.float16)
    out = np.empty(x.shape, np.float16)
    got = storage_array(x, np.float16, out)
    assert np.shares_memory(got, out) and got.view(np.uint16).tobytes() == want.view(np.uint16).tobytes()
    with pytest.raises(ValueError, match="C-contiguous"):
        storage_array(x, np.float16, np.empty(x.shape, np.float32))


def test_the_writer_creates_the_schema_shapes(tmp_path):
    """Every dataset the writer creates has the shape the checks expect (one list of fields and shapes)."""
    from synth.shards.schema import DATASETS, OPTIONAL, expected_shape
    n, k, v, crop = 5, 17, 300, 20
    w = ShardWriter(tmp_path / "s.h5", {"x": 1}, n, k, ["seq"], vertices=("float16", v), silhouette=(crop, crop),
                    images=True)
    w.close()
    with h5py.File(tmp_path / "s.h5", "r") as f:
        shapes = {name: f[name].shape for name in f if name != "sources"}
    assert set(shapes) == set(DATASETS) | set(OPTIONAL)
    assert shapes == {name: expected_shape(name, n, k, v, crop) for name in shapes}
    assert shapes["silhouette"] == (n, crop, 3)  # 20 pixels bit-packed into 3 bytes per row
