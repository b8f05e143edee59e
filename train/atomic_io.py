"""Atomic file writes: a temporary file in the target folder, fsync, rename over the target.

A killed run never leaves a half-written output under the final name, so a
rerun can trust every file that exists.
"""
from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, Union

from synth.shards import fsync_dir

__all__ = ["atomic_open", "write_atomic"]


@contextmanager
def atomic_open(path, mode: str = "wb") -> Iterator:
    """``with atomic_open(p) as f: ...`` writes ``p`` atomically (nothing appears on error)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    fsync_dir(str(path.parent))


def write_atomic(path, data: Union[bytes, str]) -> Path:
    with atomic_open(path, "wb") as f:
        f.write(data.encode() if isinstance(data, str) else data)
    return Path(path)
