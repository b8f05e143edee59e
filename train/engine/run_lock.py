"""One training per run folder: ``OUT/.train.lock`` (``synth.folder_lock``), taken by rank 0.

A second ``xformer train`` on the same ``train.out_dir`` (a double start, two array
jobs with the same index) would interleave two runs' checkpoints and logs; it is
refused at start-up, before it writes anything, with the holder's pid and host.
The kernel drops the lock when the holder exits, however it exits, so a killed run
never blocks the next one.  Under ``torchrun`` every rank learns the answer (one
all-reduce), so all of them stop together.
"""
from __future__ import annotations

from pathlib import Path

import torch

from synth.folder_lock import FolderBusy, FolderLock
from train.config import ConfigError
from train.engine.distributed import all_reduce_sum

__all__ = ["LOCK_NAME", "take_run_lock"]

LOCK_NAME = ".train.lock"


class _NoLock:
    def release(self):
        pass


def take_run_lock(out_dir, is_main: bool, device=None):
    """The run folder's lock (an object with ``release()``); :class:`ConfigError` when it is taken."""
    lock, message = _NoLock(), ""
    if is_main:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        try:
            lock = FolderLock(out_dir, LOCK_NAME, "a training").held()
        except FolderBusy as e:
            message = f"{e}; wait for it to finish or use another train.out_dir"
    busy = all_reduce_sum(torch.tensor([float(bool(message))], device=device))
    if busy.item() > 0:
        raise ConfigError(message or f"{out_dir}: the run folder is in use by another training (see rank 0)")
    return lock
