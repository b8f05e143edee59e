"""``xformer train`` as a function: config -> checks -> task -> data -> Trainer.fit().

Everything that can fail for a user reason (bad key, bad value, missing
path, incompatible shards, unknown body model) fails here, before the first
step, as a :class:`train.config.ConfigError`.
"""
from __future__ import annotations

import logging
import random
from typing import Dict, Optional

import numpy as np
import torch

from train.config import ConfigError, RunConfig, check_paths
from train.data.build import build_dataset
from train.data.integrity import DataChecks
from train.engine.checkpoint import newest_checkpoint
from train.engine.trainer import Trainer
from train.evaluation.evaluate import evaluate
from train.tasks.spec import build_task, init_from_checkpoint, spec_from_config

__all__ = ["prepare", "run_training", "seed_everything"]


def seed_everything(seed: int, deterministic: bool = True) -> None:
    random.seed(seed)
    np.random.seed(seed % (2 ** 32))
    torch.manual_seed(seed)
    if deterministic:
        torch.backends.cudnn.deterministic = True
        torch.backends.cudnn.benchmark = False


def prepare(cfg: RunConfig, resume: Optional[str] = None, checks: Optional[DataChecks] = None):
    """Build (task, train data, val data) and check everything; no training yet.

    Every data file is checked first; the bad ones of all sources stop the run in one
    message (or are dropped and listed with ``checks.skip_bad``).
    """
    check_paths(cfg)
    seed_everything(cfg.train.seed, cfg.train.deterministic)
    task = build_task(spec_from_config(cfg))
    if cfg.model.init_from and not resume:
        init_from_checkpoint(task, cfg.model.init_from)
    checks = checks if checks is not None else DataChecks()
    train_data = build_dataset(cfg.data, task, "train", checks)
    val_data = build_dataset(cfg.data, task, "val", checks)
    checks.finish()
    return task, train_data, val_data


def _visualize(task, model, dataset, device, path, n):
    from train.evaluation.visualize import plot_predictions

    plot_predictions(task, model, dataset, device, path, n)


def resolve_resume(cfg: RunConfig, resume: Optional[str], trust: bool = False) -> Optional[str]:
    """``"auto"``: the newest complete checkpoint of ``train.out_dir`` (None: start a new run)."""
    if resume != "auto":
        return resume
    log = logging.getLogger(__name__)
    found = newest_checkpoint(cfg.train.out_dir, trust, warn=lambda m: log.warning(f"--resume auto: {m}"))
    if found is None:
        log.info(f"--resume auto: no checkpoint in {cfg.train.out_dir}/checkpoints yet: starting a new run")
        return None
    return str(found)


def run_training(cfg: RunConfig, resume: Optional[str] = None, checks: Optional[DataChecks] = None,
                 trust_checkpoint: bool = False) -> Dict:
    """Train; ``resume`` a checkpoint path or ``"auto"``; ``trust_checkpoint`` allows full-pickle files."""
    resume = resolve_resume(cfg, resume, trust_checkpoint)
    task, train_data, val_data = prepare(cfg, resume, checks)
    trainer = Trainer(cfg, task, train_data, val_data, resume=resume, evaluate_fn=evaluate,
                      visualize_fn=_visualize, trust_checkpoint=trust_checkpoint)
    try:
        return trainer.fit()
    finally:
        from train.engine.distributed import cleanup

        cleanup(trainer.dist)


__all__ += ["ConfigError"]
