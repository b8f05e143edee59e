"""Atomic checkpoints with everything a bit-for-bit resume needs.

A checkpoint is one ``torch.save`` dict: ``model`` (unwrapped state dict),
``optimizer``, ``scheduler``, ``scaler``, ``step``, ``samples_seen`` (the
data-stream position), ``rng`` (torch CPU/CUDA, numpy, python states),
``config`` (the run's config as a plain dict), ``model_spec`` (what
:func:`train.build.build_task` needs to rebuild the network), ``best`` and
``metrics``.  Writes go to a temporary file in the same folder, are fsynced and
renamed over the target, so a killed run leaves the previous checkpoint intact.
"""
from __future__ import annotations

import os
import random
import tempfile
from pathlib import Path
from typing import Any, Dict, Optional

import numpy as np
import torch

__all__ = ["save_checkpoint", "load_checkpoint", "rng_state", "set_rng_state", "CheckpointError"]

FORMAT_VERSION = 1


class CheckpointError(RuntimeError):
    pass


def rng_state() -> Dict[str, Any]:
    st = {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        st["cuda"] = torch.cuda.get_rng_state_all()
    return st


def set_rng_state(st: Dict[str, Any]) -> None:
    torch.set_rng_state(st["torch"])
    np.random.set_state(st["numpy"])
    random.setstate(st["python"])
    if "cuda" in st and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(st["cuda"])


def save_checkpoint(path, state: Dict[str, Any]) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = dict(state, format_version=FORMAT_VERSION)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(state, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def load_checkpoint(path, map_location="cpu") -> Dict[str, Any]:
    path = Path(path)
    if path.is_dir():
        cand = path / "checkpoints" / "last.pt"
        path = cand if cand.exists() else path / "last.pt"
    if not path.exists():
        raise CheckpointError(f"checkpoint {str(path)!r} does not exist")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=False)
    except Exception as e:  # truncated or not a checkpoint
        raise CheckpointError(f"{path}: cannot read checkpoint ({e})") from None
    if not isinstance(ckpt, dict) or "model" not in ckpt:
        raise CheckpointError(f"{path}: not an xformer checkpoint")
    return ckpt


def unwrap(model: torch.nn.Module) -> torch.nn.Module:
    return model.module if hasattr(model, "module") else model


def find_checkpoint(out_dir, which: str = "last") -> Optional[Path]:
    p = Path(out_dir) / "checkpoints" / f"{which}.pt"
    return p if p.exists() else None
