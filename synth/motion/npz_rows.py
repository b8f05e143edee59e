"""Rows of an array inside an ``.npz`` file, read without the rest of it.

``np.load`` reads a member of an ``.npz`` whole and checks its CRC-32 on the way. A generator
shard uses a few hundred frames of a motion sequence (every 12th frame at 10 of 120 fps), so
reading the member whole was most of the cost of loading an AMASS sequence. A member that
``np.savez`` stored uncompressed is a ``.npy`` file at a fixed place in the zip archive:
``member_rows`` reads the span from the first to the last row asked for, and nothing else.
A member stored any other way (compressed, Fortran order, object arrays, an unusual archive)
is read whole through the ``NpzFile``. Either way the rows are the same bytes as ``z[key][rows]``.

What this skips is the CRC of the member, so it suits files that were read whole and checked
once before (a scan), not files seen for the first time.
"""
import zipfile
from typing import Tuple

import numpy as np

_LOCAL_HEADER = b"PK\x03\x04"


def member_rows(z: np.lib.npyio.NpzFile, key: str, rows: np.ndarray) -> Tuple[np.ndarray, Tuple[int, ...]]:
    """``(z[key][rows], z[key].shape)``. z: an open ``np.load(path)`` of an .npz; key: a member
    name without ``.npy``; rows: (n,) int indices into the first axis. Raises ``ValueError``
    for rows outside the array and for a member whose bytes run past the file's end."""
    rows = np.asarray(rows, np.int64)
    where = _stored_array(z, key)
    if where is None:
        a = z[key]
        _check_rows(rows, a.shape)
        return np.take(a, rows, axis=0), a.shape
    offset, shape, dtype = where
    _check_rows(rows, shape)
    if len(rows) == 0:
        return np.zeros((0,) + tuple(shape[1:]), dtype), shape
    # the rows' span in one read (one copy; mapping the member and gathering from the mapping
    # cost ~2x more, a page fault per strided row)
    row_bytes = int(np.prod(shape[1:], dtype=np.int64)) * dtype.itemsize
    first, last = int(rows.min()), int(rows.max())
    span = np.empty((last - first + 1,) + tuple(shape[1:]), dtype)
    z.fid.seek(offset + first * row_bytes)
    got = z.fid.readinto(memoryview(span).cast("B"))
    if got != span.nbytes:
        raise ValueError(f"member {key}.npy ends {span.nbytes - got} bytes short")
    return np.take(span, rows - first, axis=0), shape


def _check_rows(rows, shape):
    if len(shape) == 0:
        raise ValueError("a 0-d array has no rows")
    if len(rows) and (rows.min() < 0 or rows.max() >= shape[0]):
        raise ValueError(f"rows {rows.min()}..{rows.max()} asked of an array of {shape[0]}")


def _stored_array(z, key):
    """(data offset in the file, shape, dtype) of an uncompressed C-order member, else None."""
    zf, fid = getattr(z, "zip", None), getattr(z, "fid", None)
    if zf is None or fid is None:
        return None
    try:
        info = zf.getinfo(key + ".npy")
    except KeyError:
        return None
    if info.compress_type != zipfile.ZIP_STORED or info.flag_bits & 0x1:  # compressed or encrypted
        return None
    fid.seek(info.header_offset)
    head = fid.read(30)
    if len(head) < 30 or head[:4] != _LOCAL_HEADER:
        return None
    data = info.header_offset + 30 + int.from_bytes(head[26:28], "little") + int.from_bytes(head[28:30], "little")
    fid.seek(data)
    version = np.lib.format.read_magic(fid)
    read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
    shape, fortran_order, dtype = read_header(fid)
    offset = fid.tell()
    if fortran_order or dtype.hasobject:
        return None
    nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    if offset - data + nbytes > info.file_size:
        raise ValueError(f"member {key}.npy holds {info.file_size} bytes, its header says {offset - data + nbytes}")
    fid.seek(0, 2)
    if offset + nbytes > fid.tell():
        raise ValueError(f"member {key}.npy runs past the end of the file")
    return offset, shape, dtype
