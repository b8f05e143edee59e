"""The training loop: device-agnostic, DDP under ``torchrun``, exact resume, validation.

:class:`Trainer` runs a :class:`train.tasks.task.Task` on a :class:`train.data.mixing.MixedDataset`.

* Optimiser Adam/AdamW, LR schedule per step, global-norm gradient clipping,
  AMP (autocast + GradScaler) only on CUDA, never ``.cuda()``: everything goes
  through ``self.device``.
* DDP when ``WORLD_SIZE > 1`` (``torchrun``), gloo on CPU, NCCL on CUDA; the
  data stream gives rank r the positions ``p % world == r`` of one global
  stream, so the global batch does not depend on the number of processes.
* Checkpoints (atomic) every ``ckpt_every`` steps, at the end, at the time
  limit and on SIGTERM / SIGINT / SIGUSR1 (:mod:`train.engine.preemption`: at the
  current step, exit code 128 + signal): model, optimiser, scheduler,
  scaler, step, stream position, RNG states, config.  ``resume=`` continues
  bit-for-bit on CPU.  One training per run folder (:mod:`train.engine.run_lock`).
* Validation every ``val_every`` steps on the *validation* sources only; the
  best checkpoint (``best.pt``) is chosen on ``train.best_metric``.
* Logs: tqdm bar (loss, samples/s), ``train.csv`` / ``val.csv``, TensorBoard
  if installed, ``predictions_stepN.png`` at each validation.
"""
from __future__ import annotations

import math
import sys
import time
import warnings
from contextlib import nullcontext
from pathlib import Path
from typing import Callable, Dict, Optional

import torch
from torch.utils.data import DataLoader

from train.config import RunConfig, config_to_dict, dump_config
from train.data.collate import collate, move_to
from train.data.integrity import DataReadError, read_error_message
from train.data.mixing import MixedDataset, MixturePlan, MixtureSampler, SequentialSampler
from train.engine import checkpoint as ckpt_io
from train.engine.checkpoint import load_resume_state
from train.engine.distributed import DistInfo, barrier, init_distributed, resolve_device
from train.engine.logs import RunLogger
from train.engine.optim import build_optimizer, build_scheduler
from train.engine.preemption import (
    EXIT_CODES,
    Preempted,
    StopSignals,
    agree,
    close_loader,
    ignore_stop_signals,
    interruptible,
    signal_name,
)
from train.engine.run_lock import take_run_lock
from train.tasks.task import Task

__all__ = ["Trainer", "make_train_loader", "make_eval_loader"]


def make_train_loader(dataset: MixedDataset, cfg: RunConfig, rank: int, world: int, start: int) -> DataLoader:
    plan = MixturePlan(dataset.sizes, dataset.weights, cfg.data.epoch_samples, cfg.train.seed)
    sampler = MixtureSampler(plan, rank, world, start=start)
    return DataLoader(
        dataset, batch_size=cfg.data.batch_size, sampler=sampler, collate_fn=collate,
        num_workers=cfg.data.num_workers, drop_last=True,
        # own generator: creating the iterator must not consume the global RNG (exact resume)
        generator=torch.Generator().manual_seed(cfg.train.seed),
        persistent_workers=False, pin_memory=False, worker_init_fn=ignore_stop_signals,
    )


def make_eval_loader(dataset: MixedDataset, batch_size: int, num_workers: int = 0, rank: int = 0,
                     world: int = 1, max_per_source: int = 0) -> DataLoader:
    sampler = SequentialSampler(dataset.sizes, rank, world, max_per_source)
    return DataLoader(dataset, batch_size=batch_size, sampler=sampler, collate_fn=collate,
                      num_workers=num_workers, generator=torch.Generator().manual_seed(0),
                      worker_init_fn=ignore_stop_signals)



def _grad_scaler(enabled: bool):
    """CUDA's loss scaler: ``torch.amp.GradScaler("cuda")`` from torch 2.3, ``torch.cuda.amp``'s before."""
    amp = getattr(torch, "amp", None)
    if hasattr(amp, "GradScaler"):
        return amp.GradScaler("cuda", enabled=enabled)
    return torch.cuda.amp.GradScaler(enabled=enabled)

class Trainer:
    def __init__(
        self,
        cfg: RunConfig,
        task: Task,
        train_data: MixedDataset,
        val_data: Optional[MixedDataset] = None,
        resume: Optional[str] = None,
        evaluate_fn: Optional[Callable] = None,
        visualize_fn: Optional[Callable] = None,
        trust_checkpoint: bool = False,
    ):
        self.cfg = cfg
        tc = cfg.train
        self.device = resolve_device(tc.device, _local_rank())
        if tc.threads > 0:
            torch.set_num_threads(tc.threads)
        self.dist: DistInfo = init_distributed(self.device)
        self.task = task
        self.out_dir = Path(tc.out_dir)
        self.ckpt_dir = self.out_dir / "checkpoints"
        self.train_data, self.val_data = train_data, val_data
        self.evaluate_fn, self.visualize_fn = evaluate_fn, visualize_fn

        task.to(self.device)
        model = task.model
        self.raw_model = model
        if self.dist.enabled:
            from torch.nn.parallel import DistributedDataParallel as DDP

            ids = [self.device.index] if self.device.type == "cuda" else None
            find_unused = bool(getattr(task, "ddp_find_unused", False))
            self.model = DDP(model, device_ids=ids, find_unused_parameters=find_unused)
        else:
            self.model = model
        params = [p for p in model.parameters() if p.requires_grad]
        self.optimizer = build_optimizer(params, cfg.optim)
        #: seconds spent in training steps (validation excluded), over all resumes: the clock of
        #: the time-horizon schedule
        self.train_seconds = 0.0
        self._step_clock = None
        self._clock = time.process_time if tc.clock == "cpu" else time.time
        #: training time as all ranks agree on it (their mean, one step behind): the schedule's
        #: clock, so every rank applies the same learning rate
        self._agreed_seconds = 0.0
        progress = None
        if cfg.schedule.horizon == "time":
            progress = lambda: self._agreed_seconds / (60.0 * tc.max_minutes)  # noqa: E731
        self.scheduler = build_scheduler(self.optimizer, cfg.schedule, tc.max_steps, progress)
        self.use_amp = bool(tc.amp) and self.device.type == "cuda"
        self.amp_dtype = torch.bfloat16 if self.use_amp and torch.cuda.is_bf16_supported() else torch.float16
        self.scaler = _grad_scaler(self.use_amp and self.amp_dtype == torch.float16)

        self.step = 0
        self._fit_start = 0
        self.samples_seen = 0
        self.best = {"metric": tc.best_metric, "value": math.inf, "step": -1}
        self.last_metrics: Dict = {}
        self.trust_checkpoint = bool(trust_checkpoint)
        if resume:
            self._load(resume)
        self.stop = StopSignals()
        self._flag_device = self.device  # NCCL all-reduces CUDA tensors, gloo CPU ones
        self.lock = take_run_lock(self.out_dir, self.dist.is_main, self.device)  # one training per folder
        self.logger = RunLogger(self.out_dir, enabled=self.dist.is_main, resume_step=self.step if resume else None)
        if self.dist.is_main:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            from synth.atomic_io import write_atomic
            write_atomic(self.out_dir / "config.yaml", dump_config(cfg))

    # --- checkpoints ----------------------------------------------------------------
    def state(self) -> Dict:
        return {
            "model": self.raw_model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "scaler": self.scaler.state_dict(),
            "step": self.step,
            "samples_seen": self.samples_seen,
            "rng": ckpt_io.rng_state(),
            "config": config_to_dict(self.cfg),
            "model_spec": getattr(self.task, "spec", {}),
            "best": dict(self.best),
            "metrics": dict(self.last_metrics),
            "world_size": self.dist.world_size,
            "train_seconds": self._train_time(),
        }

    def _train_time(self) -> float:
        return self.train_seconds + (self._clock() - self._step_clock if self._step_clock is not None else 0.0)

    def save(self, name: str = "last") -> Optional[Path]:
        path = None
        if self.dist.is_main:
            path = ckpt_io.save_checkpoint(self.ckpt_dir / f"{name}.pt", self.state())
        barrier()
        return path

    def _load(self, path) -> None:
        path = ckpt_io.resume_checkpoint(path)
        # CPU first: RNG states must stay CPU tensors; load_state_dict moves the rest to the model's device
        ck = ckpt_io.load_checkpoint(path, map_location="cpu", trust=self.trust_checkpoint)
        load_resume_state(path, ck, self.raw_model, self.optimizer, self.scheduler, self.scaler)
        self.step, self.samples_seen = int(ck["step"]), int(ck["samples_seen"])
        self.train_seconds = self._agreed_seconds = float(ck.get("train_seconds", 0.0))
        self.best = ck.get("best", self.best)
        old = ck.get("config", {})
        new = config_to_dict(self.cfg)
        diff = _config_diff(old, new, ignore={"train.max_steps", "train.max_minutes", "train.progress",
                                               "data.num_workers", "train.out_dir"})
        if diff and self.dist.is_main:
            warnings.warn(f"resuming with a config that differs from the checkpoint's: {', '.join(diff)}")
        if ck.get("world_size", 1) != self.dist.world_size and self.dist.is_main:
            warnings.warn("resuming with a different number of processes: same stream, different per-rank split")
        ckpt_io.set_rng_state(ck["rng"])

    # --- one step -----------------------------------------------------------------------
    def _autocast(self):
        if self.use_amp:
            return torch.autocast(device_type="cuda", dtype=self.amp_dtype)
        return nullcontext()

    def train_step(self, batch: Dict) -> Dict[str, float]:
        self.model.train()
        batch = move_to(batch, self.device)
        with self._autocast():
            out = self.task.forward(self.model, batch)
            loss, terms = self.task.loss(out, batch)
        self.optimizer.zero_grad(set_to_none=True)
        if not torch.isfinite(loss):
            self._bad_steps += 1
            if self._bad_steps >= 20:
                raise FloatingPointError(f"step {self.step}: 20 consecutive non-finite losses ({_floats(terms)})")
            self.scheduler.step()
            return {"loss": float("nan"), **_floats(terms)}
        self._bad_steps = 0
        self.scaler.scale(loss).backward()
        gnorm = None
        if self.cfg.optim.grad_clip > 0:
            self.scaler.unscale_(self.optimizer)
            gnorm = torch.nn.utils.clip_grad_norm_(self.raw_model.parameters(), self.cfg.optim.grad_clip)
        self.scaler.step(self.optimizer)
        self.scaler.update()
        self.scheduler.step()
        row = {"loss": float(loss.detach()), **_floats(terms)}
        if gnorm is not None:
            row["grad_norm"] = float(gnorm)
        return row

    # --- validation ------------------------------------------------------------------------
    def validate(self) -> Dict:
        if self.val_data is None or self.evaluate_fn is None:
            return {}
        loader = make_eval_loader(self.val_data, self.cfg.data.val_batch_size, self.cfg.data.num_workers,
                                  self.dist.rank, self.dist.world_size, self.cfg.train.val_max_samples)
        result = self.evaluate_fn(self.task, self.raw_model, interruptible(loader, self.stop, self._flag_device),
                                  self.device)
        summary = result["summary"] if "summary" in result else result
        if self.dist.is_main and self.visualize_fn is not None and self.cfg.train.num_visualize > 0:
            try:
                self.visualize_fn(self.task, self.raw_model, self.val_data, self.device,
                                  self.out_dir / f"predictions_step{self.step:06d}.png",
                                  self.cfg.train.num_visualize)
            except Exception as e:  # a plotting problem never stops training
                warnings.warn(f"prediction plot failed: {e}")
        return summary

    # --- the loop ----------------------------------------------------------------------------
    def fit(self, stop_at: Optional[int] = None) -> Dict:
        """Train to ``train.max_steps``, the time limit or a stop signal (``exit_code`` in the result).

        ``stop_at`` simulates an interruption.  A sample that cannot be read stops the run
        with a checkpoint at the current step and raises :class:`DataReadError`.
        """
        self.stop.install()
        try:
            return self._fit(stop_at)
        finally:
            self.stop.uninstall()
            self.lock.release()

    def _fit(self, stop_at: Optional[int]) -> Dict:
        tc = self.cfg.train
        world, bs = self.dist.world_size, self.cfg.data.batch_size
        global_batch = bs * world
        loader = make_train_loader(self.train_data, self.cfg, self.dist.rank, world, self.samples_seen)
        it = iter(loader)
        self._bad_steps = 0
        t0, c0 = time.time(), self._clock()
        start_step = self._fit_start = self.step
        bar = None
        if self.dist.is_main and tc.progress:
            from tqdm import tqdm

            # a time-horizon run ends on the clock: its step count has no total
            total = None if self.cfg.schedule.horizon == "time" else tc.max_steps
            bar = tqdm(total=total, initial=self.step, desc="train", dynamic_ncols=True,
                       file=sys.stderr, mininterval=1.0)
        stopped = "done"
        read_error = None
        running: Dict[str, float] = {}
        n_running = 0
        try:
            while self.step < tc.max_steps:
                if stop_at is not None and self.step >= stop_at:
                    stopped = "interrupted"
                    break
                self._step_clock = self._clock()  # data loading counts as training time
                batch, read_error = self._next_batch(it)
                why = self._stop_reason(c0, read_error)  # the same on every rank
                if why:
                    stopped = why
                    break
                row = self.train_step(batch)
                self.train_seconds += self._clock() - self._step_clock
                self._step_clock = None
                self.step += 1
                self.samples_seen += global_batch
                for k, v in row.items():
                    if math.isfinite(v):
                        running[k] = running.get(k, 0.0) + v
                n_running += 1
                elapsed = time.time() - t0
                sps = (self.step - start_step) * global_batch / max(elapsed, 1e-9)
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(loss=f"{row['loss']:.4g}", samples_s=f"{sps:.0f}", refresh=False)
                if self.step % tc.log_every == 0 or self.step == tc.max_steps:
                    mean = {k: v / n_running for k, v in running.items()}
                    self.logger.log_train(self.step, dict(samples=self.samples_seen,
                                                          lr=self.optimizer.param_groups[0]["lr"],
                                                          samples_per_s=sps, elapsed_s=elapsed, **mean))
                    running, n_running = {}, 0
                if tc.val_every and self.step % tc.val_every == 0:
                    self._validate_and_track(elapsed)
                if tc.ckpt_every and self.step % tc.ckpt_every == 0:
                    self.save("last")
        except Preempted as p:  # a stop signal during validation
            stopped = p.name
        except DataReadError as e:  # validation data that broke during the run
            stopped, read_error = "data read error", read_error_message(e)
        except KeyboardInterrupt:
            stopped = "interrupted (Ctrl-C)"
            close_loader(it)
            self.save("last")
            if bar is not None:
                bar.close()
            self.logger.close()
            raise
        close_loader(it)  # workers down before the checkpoint: nothing of theirs outlives the run
        self._step_clock = None  # a stop before the step: its wait is not training time
        if bar is not None:
            bar.close()
        if stopped == "done" or stopped == "time limit":
            if not (tc.val_every and self.step % tc.val_every == 0) or self.step == start_step:
                try:
                    self._validate_and_track(time.time() - t0)
                except Preempted as p:
                    stopped = p.name
        path = self.save("last")
        self.logger.close()
        if stopped == "data read error":
            where = f"; checkpoint at step {self.step}: {path}" if path else ""
            raise DataReadError(f"{read_error or 'a data read error on another rank'}{where} "
                                f"(replace or remove the file, or add --skip-bad, then --resume auto)")
        return {"step": self.step, "samples_seen": self.samples_seen, "stopped": stopped,
                "exit_code": EXIT_CODES.get(stopped, 0), "checkpoint": str(path) if path else None,
                "elapsed_s": time.time() - t0, "train_seconds": self.train_seconds, "clock": tc.clock,
                "best": dict(self.best), "metrics": dict(self.last_metrics),
                "out_dir": str(self.out_dir)}

    def _next_batch(self, it):
        """(batch, None), or (None, message) when a sample could not be read (or a loader worker died)."""
        try:
            return next(it), None
        except DataReadError as e:  # also when re-raised from a worker
            return None, read_error_message(e)
        except OSError as e:  # a reader that does not name its file (h5py, cv2): still no bare traceback
            return None, f"a data file could not be read ({read_error_message(e)})"
        except RuntimeError as e:
            if "DataLoader worker" not in str(e):
                raise
            return None, read_error_message(e)

    def _stop_reason(self, c0: float, read_error: Optional[str]) -> Optional[str]:
        """Why to stop before this step, agreed by all ranks (one all-reduce under DDP), or None.

        ``c0``: the clock (``train.clock``) at the start of this fit."""
        tc = self.cfg.train
        # the first step always runs: a budget smaller than the start-up still trains
        time_up = tc.max_minutes > 0 and self._clock() - c0 > 60.0 * tc.max_minutes and self.step > self._fit_start
        flags = [self._train_time(), float(time_up), float(read_error is not None)] + self.stop.flags()
        if self.dist.enabled:
            flags = agree(flags, self._flag_device)
        self._agreed_seconds = flags.pop(0) / self.dist.world_size
        if flags[1] > 0:
            return "data read error"
        return signal_name(flags[2:]) or ("time limit" if flags[0] > 0 else None)

    def _validate_and_track(self, elapsed: float) -> None:
        metrics = self.validate()
        if not metrics:
            return
        self.last_metrics = metrics
        self.logger.log_val(self.step, dict(samples=self.samples_seen, elapsed_s=elapsed, **metrics))
        key = self.cfg.train.best_metric
        if key not in metrics:
            raise KeyError(f"train.best_metric {key!r} is not among the validation metrics {sorted(metrics)}")
        value = float(metrics[key])
        if value < self.best["value"]:
            self.best = {"metric": key, "value": value, "step": self.step}
            self.save("best")


def _floats(terms: Dict) -> Dict[str, float]:
    return {k: float(v.detach()) if isinstance(v, torch.Tensor) else float(v) for k, v in terms.items()}


def _local_rank() -> int:
    import os

    return int(os.environ.get("LOCAL_RANK", 0))


def _flatten(d: Dict, prefix: str = "") -> Dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and v:
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _config_diff(old: Dict, new: Dict, ignore=()) -> list:
    a, b = _flatten(old), _flatten(new)
    keys = sorted(set(a) | set(b))
    return [k for k in keys if k not in ignore and a.get(k) != b.get(k)]
