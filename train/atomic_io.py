"""Atomic file writes: a temporary file in the target folder, fsync, rename over the target.

A killed run never leaves a half-written output under the final name, so a
rerun can trust every file that exists.  The file gets the permissions an ordinary
``open`` would give (0o666 less the umask: 0644 under 022), not ``mkstemp``'s 0600,
so others on a shared machine can read what a run wrote where the umask lets them.
"""
from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, Union

from synth.shards import fsync_dir

__all__ = ["atomic_open", "write_atomic", "current_umask"]


def current_umask() -> int:
    """The process's umask, read without changing it where the system tells it (Linux's /proc)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)  # elsewhere: set and restore at once (the only portable way to read it)
    os.umask(mask)
    return mask


@contextmanager
def atomic_open(path, mode: str = "wb") -> Iterator:
    """``with atomic_open(p) as f: ...`` writes ``p`` atomically (nothing appears on error)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        if hasattr(os, "fchmod"):
            os.fchmod(fd, 0o666 & ~current_umask())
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
