"""One writer per output: an advisory lock file that says who holds it.

``flock`` on a file in the output folder.  The kernel drops the lock when its holder
exits, however it exits (``kill -9`` included), so a lock never goes stale on one host;
the file itself only carries the holder's pid, host and start time for the message a
second writer prints.  Release unlinks the file while still holding the lock; a process
that opened the old file meanwhile sees that the path now names another inode and
retries, so two processes can never both believe they hold it.  On NFS, Linux emulates
``flock`` with POSIX byte-range locks (since 2.6.12), which the server coordinates.

Where there is no ``fcntl`` (Windows), the lock is the ``filelock`` package's (``msvcrt``
locking there; a lock file created exclusively elsewhere) on the same path, and the holder's
pid, host and start time go to a ``.holder`` file beside it for the message.
"""
import json
import os
import socket
import time
from typing import Callable, Optional, Union

__all__ = ["FolderBusy", "FolderLock"]


class FolderBusy(RuntimeError):
    """Another process holds the lock; the message names it."""


class FolderLock:
    """``with FolderLock(folder, name, what).held(wait=...):`` - ``what`` names the writer in messages."""

    def __init__(self, folder: Union[str, os.PathLike], name: str, what: str) -> None:
        self.path = os.path.join(str(folder), name)
        self.what = what
        self._fd = None          # the flock'ed descriptor; -1: held through the portable lock
        self._portable = None

    def _holder(self, fd):
        try:
            os.lseek(fd, 0, os.SEEK_SET)
            info = json.loads(os.read(fd, 4096).decode() or "{}")
        except (OSError, ValueError):
            info = {}
        if not info:
            return "another process"
        since = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(info.get("since", 0)))
        return f"pid {info.get('pid')} on {info.get('host')}, since {since}"

    def acquire(self, wait: bool = False, log: Optional[Callable[[str], None]] = None,
                poll_s: float = 0.5) -> "FolderLock":
        """Take the lock; ``wait`` False raises :class:`FolderBusy` at once when it is held."""
        try:
            import fcntl
        except ImportError:  # no flock on this system: the portable lock
            return self._acquire_portable(wait, log, poll_s)
        told = False
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = self._holder(fd)
                os.close(fd)
                told = self._wait_busy(holder, wait, log, told, poll_s)
                continue
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(self.path))
            except FileNotFoundError:
                same = False
            if not same:  # released (and unlinked) between our open and our flock: take the new file
                os.close(fd)
                continue
            os.ftruncate(fd, 0)
            os.write(fd, self._holder_record())
            self._fd = fd
            if log and told:
                log(f"lock {self.path} taken: the other run has finished")
            return self

    def _wait_busy(self, holder: str, wait: bool, log, told: bool, poll_s: float) -> bool:
        """The lock is held by ``holder``: raise FolderBusy (``wait`` False), else say so once and
        sleep ``poll_s``; returns whether it has been said."""
        if not wait:
            raise FolderBusy(f"{self.path}: {self.what} is already running here ({holder})") from None
        if log and not told:
            log(f"waiting: {self.what} is already running here ({holder}, lock {self.path})")
        time.sleep(poll_s)
        return bool(log) or told

    def _holder_record(self) -> bytes:
        return json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "since": round(time.time(), 3),
                           "what": self.what}).encode()

    def _acquire_portable(self, wait, log, poll_s) -> "FolderLock":
        """The same lock through ``filelock`` (declared in setup.cfg), for systems without fcntl."""
        import filelock

        lock = filelock.FileLock(self.path, timeout=0)
        holder_path = self.path + ".holder"
        told = False
        while True:
            try:
                lock.acquire()
                break
            except filelock.Timeout:
                try:
                    fd = os.open(holder_path, os.O_RDONLY)
                    try:
                        holder = self._holder(fd)
                    finally:
                        os.close(fd)
                except OSError:
                    holder = "another process"
                told = self._wait_busy(holder, wait, log, told, poll_s)
        with open(holder_path, "wb") as f:
            f.write(self._holder_record())
        self._portable = lock
        self._fd = -1
        if log and told:
            log(f"lock {self.path} taken: the other run has finished")
        return self

    def release(self) -> None:
        """Drop the lock and remove its file; a no-op when not held."""
        if self._fd is None:
            return
        if self._fd == -1:  # the portable lock: it removes its own file
            try:
                os.unlink(self.path + ".holder")
            except FileNotFoundError:
                pass
            self._portable.release()
            self._fd = self._portable = None
            return
        try:
            os.unlink(self.path)
        except FileNotFoundError:
            pass
        os.close(self._fd)  # closing drops the flock
        self._fd = None

    def held(self, wait: bool = False, log: Optional[Callable[[str], None]] = None) -> "FolderLock":
        """``acquire`` and return self, for ``with lock.held(...):``."""
        self.acquire(wait, log)
        return self

    def __enter__(self):
        if self._fd is None:
            self.acquire()
        return self

    def __exit__(self, *exc):
        self.release()
        return False

    def __del__(self):
        try:
            self.release()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass
