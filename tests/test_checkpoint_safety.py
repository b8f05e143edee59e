"""Checkpoints load weights-only: a pickle that would run code is refused (and does not run); what the
trainer writes loads that way, and its RNG states restore exactly."""
import os
import pickle
import random
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from synth_helpers import scratch, tmp_path  # noqa: F401 - folders pytest's pruning cannot remove mid-run

from train.engine.checkpoint import (
    DEFAULT_CHECKPOINT,
    CheckpointError,
    load_checkpoint,
    load_resume_state,
    model_spec,
    resolve_checkpoint,
    resume_checkpoint,
    rng_state,
    save_checkpoint,
    set_rng_state,
)
from train.tasks.weights import load_task

ROOT = Path(__file__).resolve().parent.parent


class _CreatesFile:
    """Unpickling this opens (creates) ``path`` for writing: what a hostile checkpoint could do."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def _cli(*args):
    env = dict(os.environ, PYTHONPATH=f"{ROOT}:{ROOT / 'tests'}", OMP_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "tools.cli", *map(str, args)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=240)


def test_a_payload_that_would_create_a_file_is_refused(tmp_path):
    target = tmp_path / "created_by_the_pickle"
    evil = tmp_path / "shared.pt"
    torch.save({"model": {}, "model_spec": {"kind": "xformer"}, "extra": _CreatesFile(target)}, evil)
    for args in (["eval", evil, tmp_path], ["train", "--resume", evil, f"train.out_dir={tmp_path / 'run'}",
                                            "data.train.m.kind=memory"]):
        r = _cli(*args)
        assert r.returncode == 2, r.stderr
        assert str(evil) in r.stderr and "refused" in r.stderr and "open" in r.stderr
        assert "--trust-checkpoint" in r.stderr and "Traceback" not in r.stderr
        assert not target.exists()  # the payload never ran
    with pytest.raises(CheckpointError, match="refused"):
        load_checkpoint(evil)
    assert not target.exists()
    with pickle.loads(pickle.dumps(_CreatesFile(target))):  # the payload is real: unpickled, it creates the file
        pass
    assert target.exists()


def test_what_the_trainer_writes_loads_weights_only_and_restores_rng(tmp_path):
    torch.manual_seed(3)
    np.random.seed(4)
    random.seed(5)
    np.random.normal(size=3)  # a cached Gaussian in numpy's legacy state
    random.gauss(0, 1)        # and in python's
    st = rng_state()
    want = (torch.rand(4), np.random.normal(size=4), [random.gauss(0, 1) for _ in range(3)], random.random())
    p = save_checkpoint(tmp_path / "c.pt", {"model": {"w": torch.ones(2)}, "rng": st, "step": 1,
                                            "config": {"a": [1, 2], "b": "x"}, "best": {"value": float("inf")}})
    raw = torch.load(p, weights_only=True)  # no global beyond what a weights-only load allows
    assert raw["format_version"] == 2
    torch.manual_seed(0)
    np.random.seed(0)
    random.seed(0)
    set_rng_state(load_checkpoint(p)["rng"])
    got = (torch.rand(4), np.random.normal(size=4), [random.gauss(0, 1) for _ in range(3)], random.random())
    assert torch.equal(want[0], got[0]) and np.array_equal(want[1], got[1]) and want[2:] == got[2:]


def test_old_format_needs_trust(tmp_path):
    old = tmp_path / "old.pt"
    torch.save({"model": {}, "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state(),
                                     "python": random.getstate()}, "format_version": 1}, old)
    with pytest.raises(CheckpointError, match=r"old\.pt: refused: .*numpy.*--trust-checkpoint"):
        load_checkpoint(old)
    ck = dict(load_checkpoint(old, trust=True), optimizer={}, scheduler={}, step=1, samples_seen=8)
    with pytest.raises(CheckpointError, match=r"cannot resume from it: written in checkpoint format 1.*init_from"):
        load_resume_state(old, ck, None, None, None, None)


def test_a_run_folder_means_one_checkpoint_to_every_reader(tmp_path):
    """load_checkpoint(RUN) and load_task(RUN) (eval, export, predict) open the same file: best.pt, else last.pt."""
    shipped = torch.load(DEFAULT_CHECKPOINT, map_location="cpu", weights_only=True)
    run = tmp_path / "run"
    best = save_checkpoint(run / "checkpoints" / "best.pt", dict(shipped, step=5))
    last = save_checkpoint(run / "checkpoints" / "last.pt", dict(shipped, step=9))
    loaded = load_task(str(run))
    assert resolve_checkpoint(run) == loaded.path == best
    assert load_checkpoint(run)["step"] == loaded.step == 5
    best.unlink()  # a run without validation has no best.pt
    loaded = load_task(str(run))
    assert resolve_checkpoint(run) == loaded.path == last
    assert load_checkpoint(run)["step"] == loaded.step == 9
    assert resolve_checkpoint("default") == resolve_checkpoint(None) == DEFAULT_CHECKPOINT
    last.unlink()
    with pytest.raises(CheckpointError, match="a folder without checkpoints/best.pt"):
        load_checkpoint(run)


def test_resuming_a_run_folder_means_its_latest_state(tmp_path):
    """A resume continues the run's last.pt even where best.pt exists; a file is itself."""
    run = tmp_path / "run"
    for name in ("best.pt", "last.pt"):
        save_checkpoint(run / "checkpoints" / name, {"step": 1})
    assert resume_checkpoint(run) == run / "checkpoints" / "last.pt"
    assert resume_checkpoint(run / "checkpoints" / "best.pt") == run / "checkpoints" / "best.pt"
    flat = tmp_path / "flat"
    save_checkpoint(flat / "last.pt", {"step": 1})  # last.pt directly in the folder
    assert resume_checkpoint(flat) == flat / "last.pt"
    (flat / "last.pt").unlink()
    with pytest.raises(CheckpointError, match="nothing to resume: a folder without checkpoints/last.pt"):
        resume_checkpoint(flat)


def test_python_factory_spec_needs_trust(tmp_path):
    ck = {"model": {}, "model_spec": {"kind": "python", "factory": "os:system", "args": {"command": "true"}}}
    with pytest.raises(CheckpointError, match="os:system.*--trust-checkpoint"):
        model_spec(ck, "x.pt")
    assert model_spec(ck, "x.pt", trust=True)["factory"] == "os:system"
