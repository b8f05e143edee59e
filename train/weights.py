"""Which checkpoint a command means, the shipped ``default`` one, and weights-only files.

* ``resolve_checkpoint(arg)``: ``None`` / ``"default"`` -> the checkpoint shipped in
  the package (``train/checkpoints/default.pt``); a run folder -> its
  ``checkpoints/best.pt``, else ``last.pt``; anything else is a file path.
* A *weights file* is what ships: a ``torch.save`` dict of tensors, plain values and
  JSON strings only (``model`` state dict, ``model_spec``, ``config_json``,
  ``card_json``, ``step``), loadable with ``torch.load(weights_only=True)``, with no
  optimiser or RNG state.  ``export_weights`` (``python -m train.weights RUN OUT``)
  writes one from a training checkpoint; every command that reads checkpoints reads
  both kinds.
* ``load_task(path)`` rebuilds the network of a checkpoint with its weights.
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, Optional

__all__ = ["DEFAULT_CHECKPOINT", "LoadedCheckpoint", "resolve_checkpoint", "export_weights", "load_task"]

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "checkpoints" / "default.pt"
WEIGHTS_FORMAT = "xformer-weights/1"


@dataclass
class LoadedCheckpoint:
    task: object                  # train.task.Task with the checkpoint's weights, in eval mode
    path: Path
    step: int = -1
    image_size: int = 224         # the crop resolution of the image branch
    config: Dict = field(default_factory=dict)


def resolve_checkpoint(arg: Optional[str]) -> Path:
    """The checkpoint file ``arg`` stands for (see the module docstring)."""
    from .checkpoint import CheckpointError

    if arg is None or arg == "default":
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


def export_weights(src, dst, card: Optional[Dict] = None) -> Path:
    """Training checkpoint ``src`` -> weights file ``dst`` (atomic); ``card``: facts for the model card."""
    import torch

    from synth.atomic_io import atomic_open

    from .checkpoint import load_checkpoint, model_spec

    src = resolve_checkpoint(str(src))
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
    """Resolve ``arg``, read it (weights only unless ``trust``), build its task, load the weights."""
    from .build import build_task
    from .checkpoint import CheckpointError, load_checkpoint, model_spec

    path = resolve_checkpoint(arg)
    ck = load_checkpoint(path, trust=trust)
    task = build_task(model_spec(ck, path, trust))
    try:
        task.model.load_state_dict(ck["model"])
    except RuntimeError as e:
        raise CheckpointError(f"{path}: its weights do not fit the network its model_spec describes "
                              f"({str(e).splitlines()[0][:200]})") from None
    task.model.eval()
    cfg = _config_of(ck)
    size = int((cfg.get("data") or {}).get("image_size") or 224)
    return LoadedCheckpoint(task, path, int(ck.get("step", -1)), size, cfg)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m train.weights",
                                description="write the weights-only file of a training checkpoint")
    p.add_argument("checkpoint", help="checkpoint file or run folder")
    p.add_argument("out", help="weights file to write (e.g. train/checkpoints/default.pt)")
    p.add_argument("--card", help="JSON file of model-card facts to store with the weights")
    a = p.parse_args(argv)
    from .checkpoint import CheckpointError

    try:
        card = json.loads(Path(a.card).read_text()) if a.card else None
        out = export_weights(a.checkpoint, a.out, card)
    except (CheckpointError, OSError, ValueError) as e:
        print(f"train.weights: {e}", file=sys.stderr)
        return 2
    print(f"written {out} ({out.stat().st_size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
