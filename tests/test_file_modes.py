"""Files the commands write get the permissions the umask gives (0644 under 022), not mkstemp's 0600,
and stay atomic: predictions, skipped list, meshes, a checkpoint, a shard and its manifest."""
import os
import stat

import pytest
from real_data_helpers import posed_persons, tiny_body_file, write_coco_annotations
from synth_helpers import cli, scratch, tmp_path  # noqa: F401 (own temp folders: concurrent sessions)


def _mode(path):
    return stat.S_IMODE(os.stat(path).st_mode)


def _with_umask(mask):
    return lambda: os.umask(mask)


@pytest.mark.parametrize("mask", [0o022, 0o077])
def test_outputs_get_the_umask_mode(tmp_path, mask):
    want = 0o666 & ~mask
    body = tiny_body_file(tmp_path / "body.npz")
    ann = write_coco_annotations(tmp_path / "ann.json", posed_persons(body, 2, seed=0))
    out = tmp_path / "pred"
    r = cli("predict", "--keypoints", ann, "--out", out, "--meshes", "obj", "--quiet",
            preexec_fn=_with_umask(mask))
    assert r.returncode == 0, r.stderr
    written = [out / "predictions.npz", out / "skipped.json", *sorted((out / "meshes").glob("*.obj"))]
    assert len(written) == 4 and {str(p): oct(_mode(p)) for p in written} == {str(p): oct(want) for p in written}
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]  # nothing left of the atomic writes
    # a checkpoint, through the trainer's own writer
    ck = tmp_path / "ck.pt"
    r = cli_python(f"from train.engine.checkpoint import save_checkpoint; save_checkpoint({str(ck)!r}, {{'step': 1}})",
                   mask)
    assert r.returncode == 0, r.stderr
    assert _mode(ck) == want
    # a shard and its manifest
    shards = tmp_path / "shards"
    r = cli("generate", "--out", shards, "--quiet", "--num-samples", 8, f"body.model={body}", "vertices=float16",
            preexec_fn=_with_umask(mask))
    assert r.returncode == 0, r.stderr
    files = sorted(shards.glob("shard-*.h5")) + [shards / "manifest.json"]
    assert len(files) >= 2 and all(_mode(f) == want for f in files), [(f.name, oct(_mode(f))) for f in files]


def cli_python(code, mask):
    import subprocess
    import sys

    from synth_helpers import REPO
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONPATH=REPO)
    return subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True,
                          timeout=120, preexec_fn=_with_umask(mask))
