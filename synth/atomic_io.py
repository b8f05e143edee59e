"""Atomic file writes: a temporary file in the target folder, fsync, rename over the target.

A killed run never leaves a half-written output under the final name, so a
rerun can trust every file that exists.  The file gets the permissions an ordinary
``open`` would give (0o666 less the umask: 0644 under 022), not ``mkstemp``'s 0600,
so others on a shared machine can read what a run wrote where the umask lets them.

Two ways in: :func:`atomic_open` / :func:`write_atomic` for a file written in one go,
and :func:`temp_path` + :func:`publish` for one written over a long time by another
library (an HDF5 shard): the temporary name says which host and process wrote it, so
a later run can tell a killed run's leftovers (:data:`TEMP_RE`) from a live one's.
"""
from __future__ import annotations

import hashlib
import mmap
import os
import re
import socket
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, Optional, Union

__all__ = ["atomic_open", "write_atomic", "publish", "temp_path", "TEMP_RE", "fsync_dir", "fsync_file",
           "fsync_file_into",            "sha256_file", "current_umask"]

#: a :func:`temp_path` name: (final name, host, pid)
TEMP_RE = re.compile(r"^(.+)\.tmp-(.+)-(\d+)$")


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


def fsync_dir(path: Union[str, os.PathLike]) -> None:
    """Push a folder's entries (a rename into it) to the disk; best effort where folders cannot be opened."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def fsync_file(path: Union[str, os.PathLike]) -> None:
    """Push a closed file's bytes to the disk (``OSError`` when that fails)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_file_into(path: Union[str, os.PathLike], failed: list) -> None:
    """:func:`fsync_file` for a thread: its ``OSError`` goes into ``failed``, for the starting thread to raise."""
    try:
        fsync_file(path)
    except OSError as e:
        failed.append(e)


def sha256_file(path: Union[str, os.PathLike]) -> str:
    """Hex sha256 of a file, hashed from a memory map (no copies of the page cache, ~10% faster)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        if os.fstat(f.fileno()).st_size:
            with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as m:
                h.update(m)
    return h.hexdigest()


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
    """Write ``data`` (text as UTF-8) to ``path`` atomically; returns the path."""
    with atomic_open(path, "wb") as f:
        f.write(data.encode() if isinstance(data, str) else data)
    return Path(path)


def temp_path(path: Union[str, os.PathLike]) -> str:
    """The temporary name beside ``path`` that this process writes it under before :func:`publish`."""
    return f"{os.fspath(path)}.tmp-{socket.gethostname()}-{os.getpid()}"


def publish(tmp: Union[str, os.PathLike], path: Union[str, os.PathLike], digest: bool = False) -> Optional[str]:
    """Put the closed file ``tmp`` at ``path``: fsync it, rename it over ``path``, fsync the folder.

    ``digest``: also return its hex sha256, computed while the fsync waits for the disk (both
    release the GIL). Either way, a file at its final name is complete on disk."""
    hexdigest = None
    if digest:
        failed = []
        worker = threading.Thread(target=fsync_file_into, args=(tmp, failed))
        worker.start()
        try:
            hexdigest = sha256_file(tmp)
        finally:
            worker.join()
        if failed:
            raise failed[0]
    else:
        fsync_file(tmp)
    os.replace(tmp, path)
    fsync_dir(os.path.dirname(os.path.abspath(path)))
    return hexdigest
