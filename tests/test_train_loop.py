"""Trainer loop: it learns, checkpoints atomically, and resumes bit-for-bit (CPU)."""
import csv

import torch
from train_stubs import StubTask, memory_dataset, stub_config

from train.engine.checkpoint import load_checkpoint
from train.engine.trainer import Trainer

torch.set_num_threads(1)


def _params(model):
    return torch.cat([p.detach().flatten() for p in model.parameters()])


def _run(tmp, steps, stop_at=None, resume=None, workers=0):
    torch.manual_seed(0)
    cfg = stub_config(tmp, max_steps=steps)
    cfg.data.num_workers = workers
    task = StubTask()
    tr = Trainer(cfg, task, memory_dataset(48, sources=2, weights=[0.7, 0.3]), resume=resume)
    out = tr.fit(stop_at=stop_at)
    return task.model, out


def test_loss_decreases_and_logs(tmp_path):
    cfg = stub_config(tmp_path, max_steps=60, log_every=10, ckpt_every=0)
    cfg.optim.lr, cfg.schedule.name = 1e-2, "constant"
    torch.manual_seed(0)
    task = StubTask(dropout=0.0)
    out = Trainer(cfg, task, memory_dataset(64)).fit()
    rows = list(csv.DictReader(open(tmp_path / "train.csv")))
    assert len(rows) == 6 and float(rows[-1]["loss"]) < 0.5 * float(rows[0]["loss"])
    assert {"samples_per_s", "lr", "l_joints", "grad_norm"} <= set(rows[0])
    assert out["step"] == 60 and (tmp_path / "checkpoints" / "last.pt").exists()
    assert (tmp_path / "config.yaml").exists()


def test_resume_is_bit_for_bit(tmp_path):
    full, _ = _run(tmp_path / "a", 10)
    _run(tmp_path / "b", 10, stop_at=5)  # "killed" right after the step-5 checkpoint
    ck = load_checkpoint(tmp_path / "b" / "checkpoints" / "last.pt")
    assert ck["step"] == 5 and ck["samples_seen"] == 40
    resumed, out = _run(tmp_path / "b", 10, resume=str(tmp_path / "b" / "checkpoints" / "last.pt"))
    assert out["step"] == 10
    assert torch.equal(_params(full), _params(resumed))
    rows = list(csv.DictReader(open(tmp_path / "b" / "train.csv")))
    assert [int(r["step"]) for r in rows] == list(range(1, 11))


def test_resume_with_workers_matches(tmp_path):
    full, _ = _run(tmp_path / "a", 6)
    _run(tmp_path / "b", 6, stop_at=5, workers=2)
    resumed, _ = _run(tmp_path / "b", 6, resume=str(tmp_path / "b"), workers=2)
    assert torch.equal(_params(full), _params(resumed))
