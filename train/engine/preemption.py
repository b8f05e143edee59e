"""Stopping a training run on a signal, at a step boundary, the same step on every rank.

SLURM sends SIGTERM at preemption or at the time limit (SIGKILL follows after
``KillWait``, 30 s by default; ``--signal=USR1@90`` asks for an early SIGUSR1),
Kubernetes sends SIGTERM and waits ``terminationGracePeriodSeconds`` (30 s), a
terminal sends SIGINT.  :class:`StopSignals` turns each of them into a request
the trainer reads once per step: the step in flight finishes, the checkpoint is
written at that step, and the process exits with ``128 + signal number``
(:data:`EXIT_CODES`, the shell's convention for "killed by that signal").  A
second signal gets the default action at once (no checkpoint).

* :func:`agree` combines the per-rank flags with one all-reduce, so under
  ``torchrun`` every rank stops at the same step (rank 0 writes the checkpoint);
* :func:`interruptible` wraps the validation loader so that a request during a
  long validation stops it after the current batch, on every rank;
* :func:`ignore_stop_signals` is the DataLoader workers' ``worker_init_fn``: a
  signal sent to the whole process group (Ctrl-C, SLURM) must not kill a worker
  under the main process, which shuts them down itself.
"""
from __future__ import annotations

import logging
import signal
import threading
from typing import Iterable, List, Optional, Sequence

import torch

from train.data.integrity import DataReadError, read_error_message
from train.engine.distributed import all_reduce_sum

__all__ = ["STOP_SIGNALS", "EXIT_CODES", "Preempted", "StopSignals", "agree", "interruptible",
           "ignore_stop_signals"]

STOP_SIGNALS = ("SIGTERM", "SIGINT", "SIGUSR1")
EXIT_CODES = {name: 128 + int(getattr(signal, name)) for name in STOP_SIGNALS}  # 143, 130, 138 on Linux


class Preempted(Exception):
    """Raised out of validation when a stop was requested; carries the signal's name."""

    def __init__(self, name: str):
        super().__init__(f"stopped by {name}")
        self.name = name


class StopSignals:
    """Records the first stop signal; ``with stop.installed():`` around the loop."""

    def __init__(self, names: Sequence[str] = STOP_SIGNALS, log=None):
        self.names = [n for n in names if hasattr(signal, n)]
        self.received: Optional[str] = None
        self._old = {}
        self._log = log or logging.getLogger(__name__).warning

    def _handler(self, signum, frame):
        name = signal.Signals(signum).name
        if self.received is not None:  # the second one: the default action, now
            self.uninstall()
            signal.raise_signal(signum)
            return
        self.received = name
        self._log(f"\n{name} received: stopping after this step with a checkpoint (send it again to stop at once)")

    def install(self) -> bool:
        if threading.current_thread() is not threading.main_thread():
            return False  # signal handlers can only be set from the main thread
        for n in self.names:
            sig = getattr(signal, n)
            self._old[sig] = signal.signal(sig, self._handler)
        return True

    def uninstall(self) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old if old is not None else signal.SIG_DFL)
        self._old = {}

    def installed(self):
        stop = self

        class _Ctx:
            def __enter__(self):
                stop.install()
                return stop

            def __exit__(self, *exc):
                stop.uninstall()
                return False

        return _Ctx()

    def flags(self) -> List[float]:
        return [float(self.received == n) for n in STOP_SIGNALS]


def agree(flags: Sequence[float], device=None) -> List[float]:
    """Sum of each flag over the ranks (one all-reduce; the flags themselves in a single process)."""
    t = torch.tensor(list(flags), dtype=torch.float64, device=device)
    return all_reduce_sum(t).tolist()


def signal_name(summed: Sequence[float]) -> Optional[str]:
    """The first signal any rank received (by :data:`STOP_SIGNALS` order), from :func:`agree`'d flags."""
    for n, v in zip(STOP_SIGNALS, summed):
        if v > 0:
            return n
    return None


class _Interruptible:
    def __init__(self, loader, stop: StopSignals, device=None):
        self.loader, self.stop, self.device = loader, stop, device
        self.dataset = loader.dataset

    def __len__(self):
        return len(self.loader)

    def __iter__(self):
        import torch.distributed as dist

        n = len(self.loader)
        checked = n
        if dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1:
            # ranks may hold one batch more or less: agree only over the batches all of them have
            lens = torch.zeros(dist.get_world_size(), dtype=torch.float64, device=self.device)
            lens[dist.get_rank()] = n
            checked = int(all_reduce_sum(lens).min().item())
        it, i = iter(self.loader), 0
        try:
            while True:
                error = None
                try:
                    batch = next(it)
                except StopIteration:
                    return
                except DataReadError as e:
                    error = read_error_message(e)
                if i < checked:  # one agreement per batch: a stop or a read error ends validation on every rank
                    flags = agree(self.stop.flags() + [float(error is not None)], self.device)
                    if flags[-1] > 0:
                        raise DataReadError(error or "validation data could not be read on another rank")
                    name = signal_name(flags[:-1])
                    if name:
                        raise Preempted(name)
                if error is not None:
                    raise DataReadError(error)
                yield batch
                i += 1
        finally:
            close_loader(it)


def interruptible(loader, stop: StopSignals, device=None) -> Iterable:
    """``loader`` that raises :class:`Preempted` before the next batch once a stop is agreed."""
    return _Interruptible(loader, stop, device)


def close_loader(it) -> None:
    """Shut a DataLoader iterator's workers down now (not whenever the iterator is collected).

    An iterator kept alive by a traceback would otherwise still have workers when the
    interpreter exits, and multiprocessing's exit handler waits for them.
    """
    shutdown = getattr(it, "_shutdown_workers", None)
    if shutdown is not None:
        shutdown()


WORKER_GRACE_S = 20  # a worker that got SIGTERM ends by itself after this, if the main process never stops it


def _worker_sigterm(signum, frame):
    signal.alarm(WORKER_GRACE_S)  # SIGALRM's default action ends the process


def ignore_stop_signals(worker_id: int = 0) -> None:
    """DataLoader ``worker_init_fn``: workers leave the stop signals to the main process.

    A signal sent to every process of a job (Ctrl-C to the process group, SLURM's SIGTERM to
    the step) must not kill a worker under the running step: the main process's SIGCHLD
    check would raise wherever it is.  SIGINT and SIGUSR1 are ignored; SIGTERM (also what
    multiprocessing sends leftover workers at interpreter exit) ends the worker after
    :data:`WORKER_GRACE_S` seconds, by when the main process has shut it down itself.
    """
    for n in STOP_SIGNALS:
        if hasattr(signal, n):
            signal.signal(getattr(signal, n), _worker_sigterm if n == "SIGTERM" else signal.SIG_IGN)
