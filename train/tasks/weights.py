"""From a checkpoint to a ready task, and weights-only files.

* ``load_task(arg)``: the one way from a checkpoint argument (a file, a run folder or
  ``"default"``, resolved by :func:`train.engine.checkpoint.resolve_checkpoint`) to its
  task with the checkpoint's weights, in eval mode; ``xformer eval`` / ``export`` /
  ``predict`` and the protocol evaluation use it.
* A *weights file* is what ships: a ``torch.save`` dict of tensors, plain values and
  JSON strings only (``model`` state dict, ``model_spec``, ``config_json``,
  ``card_json``, ``step``), loadable with ``torch.load(weights_only=True)``, with no
  optimiser or RNG state.  ``export_weights`` (``python -m train.tasks.weights RUN OUT``)
  writes one from a training checkpoint; every command that reads checkpoints reads
  both kinds.
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, Optional

__all__ = ["LoadedCheckpoint", "export_weights", "load_task", "WEIGHTS_FORMAT"]

WEIGHTS_FORMAT = "xformer-weights/1"


@dataclass
class LoadedCheckpoint:
    task: object                  # train.tasks.task.Task with the checkpoint's weights, in eval mode
    path: Path
    step: int = -1
    image_size: int = 224         # the crop resolution of the image branch
    config: Dict = field(default_factory=dict)


def export_weights(src, dst, card: Optional[Dict] = None) -> Path:
    """Training checkpoint ``src`` -> weights file ``dst`` (atomic); ``card``: facts for the model card."""
    import torch

    from synth.atomic_io import atomic_open
    from train.engine.checkpoint import load_checkpoint, model_spec, resolve_checkpoint

    src = resolve_checkpoint(src)
    ck = load_checkpoint(src)
    state = {
        "format": WEIGHTS_FORMAT,
        "model": {k: v.detach().cpu().contiguous() for k, v in ck["model"].items()},
        "model_spec": model_spec(ck, src),
        "config_json": json.dumps(ck.get("config") or {}, sort_keys=True),
        "card_json": json.dumps(card or {}, sort_keys=True),
        "step": int(ck.get("step", -1)),
    }
    with atomic_open(dst) as f:
        torch.save(state, f)
    return Path(dst)


def _config_of(ck: Dict) -> Dict:
    if isinstance(ck.get("config_json"), str):
        return json.loads(ck["config_json"])
    return ck.get("config") or {}


def load_task(arg: Optional[str], trust: bool = False) -> LoadedCheckpoint:
    """Resolve ``arg``, read it (weights only unless ``trust``), build its task, load the weights.

    Raises :class:`train.engine.checkpoint.CheckpointError` (unreadable, refused, weights of another
    network) or :class:`train.config.ConfigError` (a model spec this version cannot build).
    """
    from train.engine.checkpoint import load_checkpoint, load_model_state, model_spec, resolve_checkpoint
    from train.tasks.spec import build_task

    path = resolve_checkpoint(arg)
    ck = load_checkpoint(path, trust=trust)
    task = build_task(model_spec(ck, path, trust))
    load_model_state(path, task.model, ck["model"])
    task.model.eval()
    cfg = _config_of(ck)
    size = int((cfg.get("data") or {}).get("image_size") or 224)
    return LoadedCheckpoint(task, path, int(ck.get("step", -1)), size, cfg)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m train.tasks.weights",
                                description="write the weights-only file of a training checkpoint")
    p.add_argument("checkpoint", help="checkpoint file or run folder")
    p.add_argument("out", help="weights file to write (e.g. train/checkpoints/default.pt)")
    p.add_argument("--card", help="JSON file of model-card facts to store with the weights")
    a = p.parse_args(argv)
    from train.engine.checkpoint import CheckpointError

    try:
        card = json.loads(Path(a.card).read_text()) if a.card else None
        out = export_weights(a.checkpoint, a.out, card)
    except (CheckpointError, OSError, ValueError) as e:
        print(f"train.tasks.weights: {e}", file=sys.stderr)
        return 2
    print(f"written {out} ({out.stat().st_size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
