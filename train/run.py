"""``xformer train`` as a function: config -> checks -> task -> data -> Trainer.fit().

Everything that can fail for a user reason (bad key, bad value, missing
path, incompatible shards, unknown body model) fails here, before the first
step, as a :class:`train.config.ConfigError`.
"""
from __future__ import annotations

import random
from typing import Dict, Optional

import numpy as np
import torch

from .build import build_task, init_from_checkpoint, spec_from_config
from .config import ConfigError, RunConfig, check_paths
from .data.build import build_dataset
from .evaluate import evaluate
from .trainer import Trainer

__all__ = ["prepare", "run_training", "seed_everything"]


def seed_everything(seed: int, deterministic: bool = True) -> None:
    random.seed(seed)
    np.random.seed(seed % (2 ** 32))
    torch.manual_seed(seed)
    if deterministic:
        torch.backends.cudnn.deterministic = True
        torch.backends.cudnn.benchmark = False


def prepare(cfg: RunConfig, resume: Optional[str] = None):
    """Build (task, train data, val data) and check everything; no training yet."""
    check_paths(cfg)
    seed_everything(cfg.train.seed, cfg.train.deterministic)
    task = build_task(spec_from_config(cfg))
    if cfg.model.init_from and not resume:
        init_from_checkpoint(task, cfg.model.init_from)
    train_data = build_dataset(cfg, task, "train")
    val_data = build_dataset(cfg, task, "val")
    if cfg.train.best_metric and val_data is None and cfg.train.val_every:
        pass  # no validation split: no best checkpoint (never select on training or test data)
    return task, train_data, val_data


def _visualize(task, model, dataset, device, path, n):
    from .visualize import plot_predictions

    plot_predictions(task, model, dataset, device, path, n)


def run_training(cfg: RunConfig, resume: Optional[str] = None) -> Dict:
    task, train_data, val_data = prepare(cfg, resume)
    if resume:
        from .checkpoint import load_checkpoint

        load_checkpoint(resume)  # readable?  (fails with a clear message before any work)
    trainer = Trainer(cfg, task, train_data, val_data, resume=resume, evaluate_fn=evaluate,
                      visualize_fn=_visualize)
    try:
        return trainer.fit()
    finally:
        from .distributed import cleanup

        cleanup(trainer.dist)


__all__ += ["ConfigError"]
