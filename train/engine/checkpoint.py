"""Atomic checkpoints with everything a bit-for-bit resume needs.

A checkpoint is one ``torch.save`` dict: ``model`` (unwrapped state dict),
``optimizer``, ``scheduler``, ``scaler``, ``step``, ``samples_seen`` (the
data-stream position), ``rng`` (torch CPU/CUDA, numpy, python states),
``config`` (the run's config as a plain dict), ``model_spec`` (what
:func:`train.tasks.spec.build_task` needs to rebuild the network), ``best`` and
``metrics``.  Writes go to a temporary file in the same folder, are fsynced and
renamed over the target, so a killed run leaves the previous checkpoint intact.

Loading is safe by default: ``torch.load(weights_only=True)``, which rebuilds only
tensors and plain containers and refuses any other global the pickle names (a
pickle can otherwise run code while it loads).  Every value in a checkpoint is
therefore a tensor, number, string, list or dict: the numpy and python RNG
states are stored as a tensor and lists (``format_version`` 2).  A file that asks
for anything else needs ``trust=True`` (``--trust-checkpoint``), meant for files
the user wrote; a run resumes only from a file of this format (its weights still
start a run through ``model.init_from``).  A ``python`` model spec (a factory called by
name) is likewise only followed from a trusted file (:func:`model_spec`).
"""
from __future__ import annotations

import inspect
import random
import re
from pathlib import Path
from typing import Any, Dict, Optional

import numpy as np
import torch

from synth.atomic_io import atomic_open

__all__ = ["save_checkpoint", "load_checkpoint", "resolve_checkpoint", "resume_checkpoint", "DEFAULT_CHECKPOINT",
           "rng_state", "set_rng_state", "CheckpointError", "model_spec", "newest_checkpoint", "load_model_state",
           "load_resume_state", "RESUME_KEYS"]

DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[1] / "checkpoints" / "default.pt"
FORMAT_VERSION = 2
RESUME_KEYS = ("model", "optimizer", "scheduler", "step", "samples_seen", "rng")
TRUST_HINT = "if you wrote this file yourself (e.g. with an older version), pass --trust-checkpoint"


class CheckpointError(RuntimeError):
    pass


def rng_state() -> Dict[str, Any]:
    """torch / numpy / python (/ CUDA) RNG states as tensors and lists (weights-only loadable)."""
    name, keys, pos, has_gauss, cached = np.random.get_state()
    version, words, gauss_next = random.getstate()
    st = {"torch": torch.get_rng_state(),
          "numpy": {"bit_generator": str(name), "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
                    "has_gauss": int(has_gauss), "cached_gaussian": float(cached)},
          "python": {"version": int(version), "state": list(words), "gauss_next": gauss_next}}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        st["cuda"] = torch.cuda.get_rng_state_all()
    return st


def set_rng_state(st: Dict[str, Any]) -> None:
    torch.set_rng_state(st["torch"])
    n, p = st["numpy"], st["python"]
    np.random.set_state((n["bit_generator"], np.asarray(n["keys"]).astype(np.uint32), n["pos"], n["has_gauss"],
                         n["cached_gaussian"]))
    random.setstate((p["version"], tuple(p["state"]), p["gauss_next"]))
    if "cuda" in st and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(st["cuda"])


def resolve_checkpoint(arg) -> Path:
    """The checkpoint file a user's checkpoint argument stands for: the one rule of every command.

    * ``None`` / ``"default"``: the checkpoint shipped in the package (``train/checkpoints/default.pt``);
    * a run folder of ``xformer train``: its best checkpoint, ``checkpoints/best.pt`` (the lowest
      ``train.best_metric`` on validation), else ``checkpoints/last.pt`` (a run without validation);
      the same names directly in the folder are read too;
    * anything else: that file.

    ``xformer eval`` / ``export`` / ``predict``, :func:`load_checkpoint` and ``model.init_from``
    all go through here, so a run folder means the same file to each.  Resuming is the one
    exception: it continues a run's latest state (:func:`resume_checkpoint`, or ``--resume auto``:
    the newest complete one).
    """
    if arg is None or str(arg) == "default":
        if not DEFAULT_CHECKPOINT.exists():
            raise CheckpointError(
                f"no default checkpoint in this installation (expected {DEFAULT_CHECKPOINT}); "
                "pass a checkpoint file or a run folder of `xformer train`")
        return DEFAULT_CHECKPOINT
    p = Path(arg)
    if p.is_dir():
        for name in ("best.pt", "last.pt"):
            for cand in (p / "checkpoints" / name, p / name):
                if cand.exists():
                    return cand
        raise CheckpointError(f"{p}: a folder without checkpoints/best.pt or checkpoints/last.pt")
    return p


def resume_checkpoint(arg) -> Path:
    """The file resuming a run reads: its latest state, not its best, so a run folder means
    ``checkpoints/last.pt`` (or ``last.pt`` directly in the folder); a file is itself."""
    p = Path(arg)
    if not p.is_dir():
        return p
    for cand in (p / "checkpoints" / "last.pt", p / "last.pt"):
        if cand.exists():
            return cand
    raise CheckpointError(f"{p}: nothing to resume: a folder without checkpoints/last.pt")


def save_checkpoint(path, state: Dict[str, Any]) -> Path:
    path = Path(path)
    state = dict(state, format_version=FORMAT_VERSION)
    with atomic_open(path, "wb") as f:
        torch.save(state, f)
    return path


def _refusal(e: Exception) -> Optional[str]:
    """The global a weights-only load refused, from torch's message (None: not that refusal)."""
    m = re.search(r"Unsupported global: GLOBAL (\S+)", str(e))
    return m.group(1) if m else None


def _first_line(e: Exception) -> str:
    text = str(e)
    m = re.search(r"WeightsUnpickler error: \s*(.+)", text)  # torch's long message: its one useful line
    line = m.group(1) if m else (text.strip().splitlines() or [type(e).__name__])[0]
    return line.strip()[:160]


_LOAD_HAS_MMAP = "mmap" in inspect.signature(torch.load).parameters


def load_checkpoint(path, map_location="cpu", trust: bool = False, mmap: bool = False) -> Dict[str, Any]:
    """Read a checkpoint: a file, or what :func:`resolve_checkpoint` makes of a run folder or ``"default"``.

    ``trust`` False (the default) loads weights only; a file that asks for anything else is
    refused with a :class:`CheckpointError` naming it and what it asked for.
    """
    path = resolve_checkpoint(path)
    if not path.exists():
        raise CheckpointError(f"checkpoint {str(path)!r} does not exist")
    try:
        # torch < 2.1 has no mmap: those read the file into memory
        extra = {"mmap": mmap} if mmap and _LOAD_HAS_MMAP else {}
        ckpt = torch.load(path, map_location=map_location, weights_only=not trust, **extra)
    except Exception as e:  # refused, truncated or not a checkpoint
        why = _refusal(e)
        if why is not None:
            raise CheckpointError(f"{path}: refused: its pickle asks for {why}, which a weights-only load does "
                                  f"not allow (loading it could run code); {TRUST_HINT}") from None
        raise CheckpointError(f"{path}: cannot read checkpoint (truncated or not a torch checkpoint: "
                              f"{_first_line(e)})") from None
    if not isinstance(ckpt, dict) or "model" not in ckpt:
        raise CheckpointError(f"{path}: not an xformer checkpoint (no 'model' state)")
    return ckpt


def model_spec(ckpt: Dict[str, Any], path, trust: bool = False) -> Dict:
    """The checkpoint's ``model_spec``; a ``python`` spec (a factory named in the file) needs ``trust``."""
    spec = ckpt.get("model_spec")
    if not isinstance(spec, dict) or not spec:
        raise CheckpointError(f"{path}: no model_spec (not written by xformer train)")
    if spec.get("kind") == "python" and not trust:
        raise CheckpointError(f"{path}: refused: its model_spec calls the Python factory "
                              f"{spec.get('factory')!r}; {TRUST_HINT}")
    return spec


def newest_checkpoint(out_dir, trust: bool = False, warn=None) -> Optional[Path]:
    """The complete checkpoint of ``out_dir/checkpoints`` with the highest step (None: there is none).

    Complete = readable and holding everything a resume needs; unreadable candidates are
    reported through ``warn``; when there are candidates but none is usable it raises.
    """
    folder = Path(out_dir) / "checkpoints"
    cands = sorted(folder.glob("*.pt")) if folder.is_dir() else []
    best, problems = None, []
    for p in cands:
        try:
            ck = load_checkpoint(p, trust=trust, mmap=True)
        except CheckpointError as e:
            problems.append(str(e))
            continue
        missing = [k for k in RESUME_KEYS if k not in ck]
        if missing:
            problems.append(f"{p}: incomplete (no {', '.join(missing)})")
            continue
        key = (int(ck["step"]), p.name == "last.pt")
        if best is None or key > best[0]:
            best = (key, p)
    if best is None and problems:
        raise CheckpointError("no usable checkpoint to resume from: " + "; ".join(problems))
    for msg in problems:
        if warn:
            warn(f"skipped {msg}")
    return None if best is None else best[1]


def _mismatch(e: Exception) -> str:
    """A short account of torch's load_state_dict error (it lists every key)."""
    text = str(e)
    parts = []
    for label, pat in (("missing", r"Missing key\(s\) in state_dict: (.*?)\.\s*(?:\n|$)"),
                       ("unexpected", r"Unexpected key\(s\) in state_dict: (.*?)\.\s*(?:\n|$)")):
        m = re.search(pat, text)
        if m:
            keys = re.findall(r'"([^"]+)"', m.group(1))
            parts.append(f"{len(keys)} {label} key(s), e.g. {keys[0]!r}" if keys else label)
    sizes = re.findall(r"size mismatch for ([^:]+): copying a param with shape (\S+ ?\S*?\)?) from checkpoint, "
                       r"the shape in current model is (\S+ ?\S*?\)?)\.", text)
    if sizes:
        k, a, b = sizes[0]
        parts.append(f"{len(sizes)} shape mismatch(es), e.g. {k} is {a} in the file, {b} in this network")
    return "; ".join(parts) or text.strip().splitlines()[-1][:200]


def load_model_state(path, model, state: Dict[str, Any]) -> None:
    """``model.load_state_dict(state)``, or a :class:`CheckpointError` that says what does not fit."""
    try:
        model.load_state_dict(state)
    except RuntimeError as e:
        raise CheckpointError(f"{path}: written for a different network (other model config, body model or "
                              f"keypoint set): {_mismatch(e)}") from None


def load_resume_state(path, ck: Dict[str, Any], model, optimizer, scheduler, scaler) -> None:
    """Put a checkpoint's model / optimiser / scheduler / scaler states in place, or say why they do not fit."""
    missing = [k for k in RESUME_KEYS if k not in ck]
    if missing:
        raise CheckpointError(f"{path}: cannot resume from it: no {', '.join(missing)} (a weights-only file? "
                              f"use model.init_from to start from its weights)")
    if ck.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"{path}: cannot resume from it: written in checkpoint format "
                              f"{ck.get('format_version')}, this version resumes format {FORMAT_VERSION} "
                              f"(use model.init_from to start from its weights)")
    load_model_state(path, model, ck["model"])
    try:
        optimizer.load_state_dict(ck["optimizer"])
        scheduler.load_state_dict(ck["scheduler"])
        if "scaler" in ck:
            scaler.load_state_dict(ck["scaler"])
    except (ValueError, KeyError, RuntimeError, TypeError) as e:
        raise CheckpointError(f"{path}: its optimiser / scheduler state does not fit this run "
                              f"({type(e).__name__}: {str(e)[:160]})") from None
