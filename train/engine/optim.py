"""Optimiser and learning-rate schedule from the config.

The paper: Adam (no learning rate given); the defaults follow METRO /
Graphormer practice (Adam, lr 1e-4, no weight decay).  The schedule is a
function of the optimiser step (linear warm-up, then cosine to
``min_lr_ratio * lr``, or step decay, or constant) so that it resumes exactly.
"""
from __future__ import annotations

import math
from typing import Callable, Optional

import torch

__all__ = ["build_optimizer", "build_scheduler", "lr_factor"]


def build_optimizer(params, cfg) -> torch.optim.Optimizer:
    kw = dict(lr=cfg.lr, betas=tuple(cfg.betas), eps=cfg.eps, weight_decay=cfg.weight_decay)
    name = cfg.name.lower()
    if name == "adamw":
        return torch.optim.AdamW(params, **kw)
    return torch.optim.Adam(params, **kw)


def lr_factor(step: int, sched, max_steps: int, progress: Optional[float] = None) -> float:
    """Learning-rate multiplier at ``step``; ``progress`` in [0, 1] replaces ``step / max_steps``
    in the cosine (the time-horizon schedule)."""
    if sched.warmup_steps and step < sched.warmup_steps:
        return (step + 1) / sched.warmup_steps
    if sched.name == "constant":
        return 1.0
    if sched.name == "step":
        return sched.gamma ** (step // sched.step_every)
    if progress is None:
        span = max(1, max_steps - sched.warmup_steps)
        t = min(1.0, (step - sched.warmup_steps) / span)
    else:
        t = min(1.0, max(0.0, progress))
    return sched.min_lr_ratio + (1 - sched.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * t))


def build_scheduler(optimizer, sched, max_steps: int, progress: Optional[Callable[[], float]] = None):
    """Step-based schedule; with ``progress`` (a callable giving the fraction of the time budget
    spent) the cosine follows wall time instead: a run of N minutes decays fully in N minutes."""
    if progress is None:
        return torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: lr_factor(s, sched, max_steps))
    return torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: lr_factor(s, sched, max_steps, progress()))
