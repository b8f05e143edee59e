"""Preemption: a signal during `xformer train` writes a checkpoint at the current step and exits with
128 + the signal number; `--resume auto` then ends bit-for-bit where an uninterrupted run ends."""
import os
import random
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
import torch.multiprocessing as mp
from synth_helpers import scratch, tmp_path  # noqa: F401 - folders pytest's pruning cannot remove mid-run

from train.engine.checkpoint import load_checkpoint

ROOT = Path(__file__).resolve().parent.parent
STEPS = 60


def _base(out, delay=0.0, val_delay=0.0, workers=0, steps=STEPS, val=False):
    args = ["model.name=python",
            "model.factory=train_stubs:slow_stub_task", f"model.args={{delay: {delay}, val_delay: {val_delay}}}",
            "data.train.m.kind=memory", "data.train.m.num_samples=64", "data.augment.noise_px=2.0",
            "data.augment.dropout=0.1", "data.batch_size=8", f"data.num_workers={workers}",
            f"train.max_steps={steps}", "train.ckpt_every=1000", "train.log_every=1", "train.progress=false",
            "train.num_visualize=0", f"train.out_dir={out}"]
    if val:  # a long validation: 250 batches of 8
        args += ["data.train.m.kind=memory", "data.val.v.kind=memory", "data.val.v.num_samples=2000",
                 "data.val.v.seed=5", "data.val_batch_size=8", "train.val_every=10"]
    else:
        args += ["train.val_every=0"]
    return args


def _popen(args, cwd):
    env = dict(os.environ, PYTHONPATH=f"{ROOT}:{ROOT / 'tests'}", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, "-m", "tools.cli", "train"] + args, cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _run(args, cwd):
    p = _popen(args, cwd)
    out, err = p.communicate(timeout=300)
    return p.returncode, out, err


def _rows(path):
    try:
        return max(0, len(path.read_text().strip().splitlines()) - 1)
    except FileNotFoundError:
        return 0


def _signal_after(args, cwd, csv, rows, sig):
    """Start a run, send ``sig`` once ``csv`` has ``rows`` rows; (returncode, stdout, stderr)."""
    p = _popen(args, cwd)
    deadline = time.time() + 240
    while _rows(csv) < rows and p.poll() is None and time.time() < deadline:
        time.sleep(0.02)
    assert p.poll() is None, f"the run ended before the signal: {p.communicate()[1][-2000:]}"
    p.send_signal(sig)
    out, err = p.communicate(timeout=120)
    return p.returncode, out, err


@pytest.fixture(scope="module")
def reference(scratch):  # noqa: F811
    """An uninterrupted run's final checkpoint."""
    out = scratch / "reference" / "run"
    out.parent.mkdir(parents=True, exist_ok=True)
    rc, _, err = _run(_base(out), out.parent)
    assert rc == 0, err
    return load_checkpoint(out / "checkpoints" / "last.pt")


def _same_state(a, b):
    assert a["step"] == b["step"] == STEPS
    for k in a["model"]:
        assert torch.equal(a["model"][k], b["model"][k]), k
    for (i, sa), (_, sb) in zip(sorted(a["optimizer"]["state"].items()), sorted(b["optimizer"]["state"].items())):
        for k in ("exp_avg", "exp_avg_sq"):
            assert torch.equal(sa[k], sb[k]), (i, k)


@pytest.mark.parametrize("workers", [0, 2])
def test_sigterm_at_a_random_step_then_resume_auto_is_bit_for_bit(tmp_path, reference, workers):
    out = tmp_path / "run"
    at = random.Random(1000 + workers).randint(3, 40)
    rc, stdout, err = _signal_after(_base(out, delay=0.03, workers=workers), tmp_path, out / "train.csv", at,
                                    signal.SIGTERM)
    assert rc == 143, err
    assert "Traceback" not in err and "SIGTERM received" in err and "--resume auto" in stdout
    ck = load_checkpoint(out / "checkpoints" / "last.pt")
    assert at <= ck["step"] < STEPS and ck["samples_seen"] == 8 * ck["step"]
    assert not list((out / "checkpoints").glob("*.tmp")) and not (out / ".train.lock").exists()
    rc, stdout, err = _run(_base(out, workers=workers) + ["--resume", "auto"], tmp_path)
    assert rc == 0, err
    assert f"stopped at step {STEPS}" in stdout
    _same_state(reference, load_checkpoint(out / "checkpoints" / "last.pt"))
    steps = [int(r.split(",")[0]) for r in (out / "train.csv").read_text().strip().splitlines()[1:]]
    assert steps == list(range(1, STEPS + 1))  # rows after the checkpoint were dropped, none repeated


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGUSR1, 138)])
def test_sigint_and_sigusr1_codes(tmp_path, sig, code):
    out = tmp_path / "run"
    rc, _, err = _signal_after(_base(out, delay=0.03, workers=2), tmp_path, out / "train.csv", 5, sig)
    assert rc == code, err
    assert "Traceback" not in err
    assert load_checkpoint(out / "checkpoints" / "last.pt")["step"] >= 5


def test_sigterm_during_validation_stops_it(tmp_path):
    out = tmp_path / "run"
    # validation of 250 batches at 0.05 s each starts after the step-10 row is written
    rc, _, err = _signal_after(_base(out, delay=0.01, val_delay=0.05, workers=2, val=True), tmp_path,
                               out / "train.csv", 10, signal.SIGTERM)
    assert rc == 143, err
    assert load_checkpoint(out / "checkpoints" / "last.pt")["step"] == 10
    assert _rows(out / "val.csv") == 0  # the validation was cut short, not finished


def test_resume_auto_takes_the_newest_complete_checkpoint(tmp_path):
    out = tmp_path / "run"
    rc, stdout, err = _run(_base(out, steps=4) + ["train.ckpt_every=2", "--resume", "auto"], tmp_path)
    assert rc == 0 and "starting a new run" in err and "stopped at step 4" in stdout  # nothing to resume yet
    ck = out / "checkpoints"
    (ck / "last.pt").rename(ck / "step4.pt")
    (ck / "last.pt").write_bytes((ck / "step4.pt").read_bytes()[:500])  # a truncated copy
    rc, stdout, err = _run(_base(out, steps=6) + ["--resume", "auto"], tmp_path)
    assert rc == 0, err
    assert "skipped" in err and "last.pt" in err  # named, not silently used
    rows = [int(r.split(",")[0]) for r in (out / "train.csv").read_text().strip().splitlines()[1:]]
    assert rows == [1, 2, 3, 4, 5, 6]  # continued from step 4, the newest complete one


# ---- DDP: two processes, only rank 1 gets the signal ------------------------------------------

def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _join_ddp(rank, world, port):
    """This process as rank ``rank`` of ``world`` (torchrun's environment, one thread, seed 0)."""
    os.environ.update(RANK=str(rank), LOCAL_RANK=str(rank), WORLD_SIZE=str(world),
                      MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.set_num_threads(1)
    torch.manual_seed(0)


def _ddp_worker(rank, world, port, out_dir, result_dir):
    _join_ddp(rank, world, port)
    from train_stubs import StubTask, memory_dataset, stub_config

    from train.engine.trainer import Trainer

    class SignalledTask(StubTask):
        calls = 0

        def forward(self, model, batch):
            SignalledTask.calls += 1
            if rank == 1 and SignalledTask.calls == 4:
                os.kill(os.getpid(), signal.SIGTERM)
            return super().forward(model, batch)

    cfg = stub_config(out_dir, max_steps=50, ckpt_every=0)
    cfg.data.batch_size = 4
    tr = Trainer(cfg, SignalledTask(dropout=0.0), memory_dataset(48))
    res = tr.fit()
    torch.save({k: res[k] for k in ("step", "stopped", "exit_code")}, os.path.join(result_dir, f"r{rank}.pt"))
    import torch.distributed as dist

    dist.destroy_process_group()


def test_ddp_every_rank_stops_at_the_same_step(tmp_path):
    out = tmp_path / "ddp"
    mp.spawn(_ddp_worker, args=(2, _free_port(), str(out), str(tmp_path)), nprocs=2, join=True)
    for k in ("RANK", "WORLD_SIZE", "LOCAL_RANK"):
        os.environ.pop(k, None)
    r0, r1 = (torch.load(tmp_path / f"r{r}.pt") for r in (0, 1))
    assert r0 == r1 == {"step": 4, "stopped": "SIGTERM", "exit_code": 143}
    assert load_checkpoint(out / "checkpoints" / "last.pt")["step"] == 4  # written by rank 0, never signalled


@pytest.mark.parametrize("clock", ["wall", "cpu"])
def test_time_budget_counts_the_configured_clock(tmp_path, clock):
    """A step that waits 0.2 s (a shared machine's other jobs, or I/O) spends wall time but no CPU
    time: a 1.2 s budget stops a wall-clock run after a few steps, a CPU-clock run not at all."""
    out = tmp_path / clock
    args = _base(out, delay=0.2, steps=30) + ["train.max_minutes=0.02", f"train.clock={clock}",
                                                 "schedule.horizon=time"]
    code, _, err = _run(args, tmp_path)
    assert code == 0, err[-2000:]
    ck = load_checkpoint(out / "checkpoints" / "last.pt", map_location="cpu")
    if clock == "wall":
        assert 5 <= ck["step"] < 30 and ck["train_seconds"] >= 1.2
    else:
        assert ck["step"] == 30 and ck["train_seconds"] < 1.2


def _ddp_lr_worker(rank, world, port, out_dir, result_dir):
    _join_ddp(rank, world, port)
    from train_stubs import StubTask, memory_dataset, stub_config

    from train.engine.trainer import Trainer

    class UnevenTask(StubTask):
        """Rank 1 is the slower machine: its own clock runs ahead of rank 0's."""
        lrs = []

        def forward(self, model, batch):
            if model.training:
                UnevenTask.lrs.append(self.trainer.optimizer.param_groups[0]["lr"])
                time.sleep(0.05 * rank)
            return super().forward(model, batch)

    cfg = stub_config(out_dir, max_steps=12, ckpt_every=0)
    cfg.data.batch_size = 4
    cfg.schedule.horizon, cfg.train.max_minutes = "time", 0.02
    cfg.train.max_steps = 12
    task = UnevenTask(dropout=0.0)
    task.trainer = tr = Trainer(cfg, task, memory_dataset(48))
    tr.fit()
    state = {k: v.detach().clone() for k, v in tr.raw_model.state_dict().items()}
    torch.save({"lrs": UnevenTask.lrs, "state": state}, os.path.join(result_dir, f"lr{rank}.pt"))
    import torch.distributed as dist

    dist.destroy_process_group()


def test_ddp_time_horizon_gives_every_rank_the_same_lr(tmp_path):
    mp.spawn(_ddp_lr_worker, args=(2, _free_port(), str(tmp_path / "ddp"), str(tmp_path)), nprocs=2, join=True)
    for k in ("RANK", "WORLD_SIZE", "LOCAL_RANK"):
        os.environ.pop(k, None)
    r0, r1 = (torch.load(tmp_path / f"lr{r}.pt") for r in (0, 1))
    assert len(r0["lrs"]) >= 3 and r0["lrs"] == r1["lrs"]
    assert len(set(r0["lrs"][1:])) > 1  # the cosine moved with the clock
    for k in r0["state"]:
        torch.testing.assert_close(r0["state"][k], r1["state"][k], rtol=0, atol=0)
