"""Two writers on one output: two `xformer generate` on one --out give one complete dataset, each shard
written once; a second training on a run folder is refused before it writes anything."""
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from synth_helpers import scratch, tmp_path  # noqa: F401 - folders pytest's pruning cannot remove mid-run

from synth.folder_lock import FolderBusy, FolderLock
from train.engine.checkpoint import load_checkpoint

ROOT = Path(__file__).resolve().parent.parent
ENV = dict(os.environ, PYTHONPATH=f"{ROOT}:{ROOT / 'tests'}", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")


def _cli(args, **kw):
    return subprocess.Popen([sys.executable, "-m", "tools.cli", *map(str, args)], cwd=ROOT, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def test_lock_excludes_and_names_the_holder(tmp_path):
    a = FolderLock(tmp_path, ".x.lock", "a writer").held()
    with pytest.raises(FolderBusy, match=rf"a writer is already running here \(pid {os.getpid()} on "):
        FolderLock(tmp_path, ".x.lock", "a writer").held()
    a.release()
    assert not (tmp_path / ".x.lock").exists()
    FolderLock(tmp_path, ".x.lock", "a writer").held().release()


def test_portable_lock_where_fcntl_is_missing(tmp_path):
    """Without fcntl (as on Windows) the filelock package's lock: it excludes a second process, names the
    holder, and leaves no file behind."""
    head = "import sys; sys.modules['fcntl'] = None; import warnings; warnings.simplefilter('ignore'); " \
           "from synth.folder_lock import FolderBusy, FolderLock; "
    code = head + (f"lock = FolderLock({str(tmp_path)!r}, '.x.lock', 'w').held(); print('held', flush=True); "
                   "sys.stdin.readline(); lock.release(); print('released', flush=True)")
    p = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, env=ENV, stdin=subprocess.PIPE,
                         stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "held"
        probe = head + (f"\ntry:\n    FolderLock({str(tmp_path)!r}, '.x.lock', 'w').held()\n"
                        "except FolderBusy as e:\n    print(e)")
        r = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, env=ENV, capture_output=True, text=True,
                           timeout=60)
        assert f"w is already running here (pid {p.pid} on " in r.stdout, r.stdout + r.stderr
        p.stdin.write("\n")
        p.stdin.flush()
        assert p.stdout.readline().strip() == "released"
    finally:
        p.kill()
        p.wait()
    assert sorted(os.listdir(tmp_path)) == []
    r = subprocess.run([sys.executable, "-c", head + f"FolderLock({str(tmp_path)!r}, '.x.lock', 'w').held()"
                        ".release(); print('ok')"], cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=60)
    assert r.stdout.strip() == "ok", r.stderr


def test_lock_of_a_killed_holder_is_free(tmp_path):
    code = ("import sys, time; from synth.folder_lock import FolderLock; "
            f"lock = FolderLock({str(tmp_path)!r}, '.x.lock', 'w').held(); print('held', flush=True); time.sleep(60)")
    p = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, env=ENV, stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "held"
    with pytest.raises(FolderBusy, match=f"pid {p.pid} "):
        FolderLock(tmp_path, ".x.lock", "w").held()
    p.send_signal(signal.SIGKILL)
    p.wait()
    FolderLock(tmp_path, ".x.lock", "w").held().release()  # the kernel dropped it: no stale lock


def test_two_generate_runs_on_one_folder(tmp_path):
    out = tmp_path / "ds"
    args = ["generate", "--out", out, "--num-samples", 12000, "--quiet", "samples_per_shard=1500", "vertices=none",
            "source.procedural_sequences=20"]
    procs = [_cli(args), _cli(args)]
    res = [p.communicate(timeout=600) for p in procs]
    for p, (o, e) in zip(procs, res):
        assert p.returncode == 0, e
    written = [int(re.search(r"(\d+) shard\(s\) written", o).group(1)) for o, _ in res]
    assert sum(written) == 8  # every shard written once: the second run waited, then found them complete
    assert any("waiting" in e for _, e in res) or 0 in written
    v = subprocess.run([sys.executable, "-m", "tools.cli", "verify", out, "--no-model"], cwd=ROOT, env=ENV,
                       capture_output=True, text=True, timeout=300)
    assert v.returncode == 0 and "8 shard(s), 12000 samples checked" in v.stdout and "OK" in v.stdout, v.stdout
    assert json.loads((out / "manifest.json").read_text())["num_samples"] == 12000
    assert sorted(n for n in os.listdir(out) if not n.startswith(".amass")) == \
        ["manifest.json"] + [f"shard-{i:05d}.h5" for i in range(8)]  # no lock or temporary file left


def test_second_training_on_a_run_folder_is_refused(tmp_path):
    out = tmp_path / "run"
    base = ["train", "model.name=python",
            "model.factory=train_stubs:slow_stub_task", "model.args={delay: 0.05}",
            "data.train.m.kind=memory", "data.train.m.num_samples=32", "data.batch_size=4", "train.max_steps=2000",
            "train.val_every=0", "train.ckpt_every=5", "train.log_every=1", "train.progress=false",
            f"train.out_dir={out}"]
    first = _cli(base)
    deadline = time.time() + 240
    while not (out / "checkpoints" / "last.pt").exists() and first.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    assert first.poll() is None
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir() if p.is_file() and p.suffix != ".csv"}
    second = _cli(base + ["train.max_steps=3"])
    _, err = second.communicate(timeout=240)
    try:
        assert second.returncode == 2, err
        assert "a training is already running here" in err and f"pid {first.pid}" in err
        assert "Traceback" not in err
        after = {p.name: p.stat().st_mtime_ns for p in out.iterdir() if p.is_file() and p.suffix != ".csv"}
        assert after == before  # config.yaml and the lock untouched
    finally:
        first.send_signal(signal.SIGTERM)
        first.communicate(timeout=120)
    assert first.returncode == 143 and load_checkpoint(out / "checkpoints" / "last.pt")["step"] >= 5
