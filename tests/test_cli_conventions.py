"""The conventions every command follows: --version, one --quiet, defaults in --help, nothing written
unasked, --device checked, a missing extra told the same way (exit 2)."""
import argparse
import configparser
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from real_data_helpers import H36M17, posed_persons, tiny_body_file, write_body3d_npz, write_coco_annotations
from synth_helpers import REPO, cli, scratch, tmp_path  # noqa: F401 (own temp folders: concurrent sessions)

from tools.cli import SUBCOMMANDS, build_parser


def _subparsers():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices


def test_version_is_the_package_version():
    r = cli("--version")
    cfg = configparser.ConfigParser()
    cfg.read(Path(REPO) / "setup.cfg")
    assert cfg["metadata"]["version"] == "attr: smpl_layer.__version__"
    from smpl_layer import __version__
    assert r.returncode == 0 and r.stdout.strip() == f"xformer {__version__}"


def test_every_command_has_quiet_and_shows_its_defaults():
    subs = _subparsers()
    assert set(subs) == set(SUBCOMMANDS)
    for name, p in subs.items():
        assert p._option_string_actions["--quiet"].help == "no progress bars; log only warnings and errors", name
        assert "--no-progress" not in p._option_string_actions, name
        text = p.format_help()
        for a in p._actions:
            if not a.option_strings or a.default in (None, False, [], argparse.SUPPRESS) or a.help is None:
                continue
            formatter = p._get_formatter()
            shown = formatter._expand_help(a) if a.help else ""
            assert "default" in shown, (name, a.option_strings, shown)
            assert str(a.default) in shown or "default" in (a.help or ""), (name, a.option_strings, shown)
        assert "--quiet" in text


def test_predict_quiet_hides_the_bar_and_device_is_checked(tmp_path):
    body = tiny_body_file(tmp_path / "body.npz")
    ann = write_coco_annotations(tmp_path / "ann.json", posed_persons(body, 4, seed=0))
    loud = cli("predict", "--keypoints", ann, "--out", tmp_path / "a", "--batch-size", 1)
    quiet = cli("predict", "--keypoints", ann, "--out", tmp_path / "b", "--batch-size", 1, "--quiet")
    assert loud.returncode == 0 and quiet.returncode == 0, loud.stderr + quiet.stderr
    assert "predict:" in loud.stderr and "person" in loud.stderr     # tqdm on stderr
    assert quiet.stderr == "" and "predicted 4 persons" in loud.stdout and "predicted 4 persons" in quiet.stdout
    import torch
    if not torch.cuda.is_available():
        r = cli("predict", "--keypoints", ann, "--out", tmp_path / "c", "--device", "cuda")
        assert r.returncode == 2 and "Traceback" not in r.stderr and r.stderr.count("\n") == 1, r.stderr
        assert "--device cuda: this torch" in r.stderr and "use --device cpu" in r.stderr
        assert not (tmp_path / "c").exists()
    r = cli("predict", "--keypoints", ann, "--out", tmp_path / "d", "--device", "tpu9")
    assert r.returncode == 2 and "--device 'tpu9'" in r.stderr and "Traceback" not in r.stderr


def test_eval_writes_nothing_unasked(tmp_path):
    """`xformer eval DATA` with the shipped checkpoint: the table on stdout, no file anywhere."""
    body = tiny_body_file(tmp_path / "body.npz")
    data = write_body3d_npz(tmp_path / "h36m17.npz", posed_persons(body, 4, seed=1), H36M17)
    work = tmp_path / "work"
    work.mkdir()
    ckpt_dir = Path(REPO) / "train" / "checkpoints"
    before = sorted(os.listdir(ckpt_dir))
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONPATH=REPO)
    r = subprocess.run([sys.executable, "-m", "tools.cli", "eval", f"h36m={data}", "--protocol", "h36m-p1"],
                       cwd=work, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "h36m (h36m-p1)" in r.stdout and "written" not in r.stdout
    assert os.listdir(work) == [] and sorted(os.listdir(ckpt_dir)) == before
    out = tmp_path / "res.json"
    r = subprocess.run([sys.executable, "-m", "tools.cli", "eval", f"h36m={data}", "--protocol", "h36m-p1",
                        "--json", str(out), "--quiet"], cwd=work, env=env, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0 and f"written {out}" in r.stdout and r.stderr == "", r.stderr
    assert json.loads(out.read_text())["results"][0]["metrics"]["count"] == 4 and os.listdir(work) == []


@pytest.mark.parametrize("blocked, argv, extra", [
    ("onnx", ["export", "default", "--onnx", "x.onnx"], "export"),
    ("trimesh", ["predict", "--keypoints", "K", "--out", "o", "--meshes", "obj"], "render"),
])
def test_a_missing_extra_is_told_the_same_way(tmp_path, blocked, argv, extra):
    body = tiny_body_file(tmp_path / "body.npz")
    ann = write_coco_annotations(tmp_path / "ann.json", posed_persons(body, 2, seed=0))
    argv = [str(ann) if a == "K" else str(tmp_path / a) if a in ("o", "x.onnx") else a for a in argv]
    code = (f"import sys; sys.modules[{blocked!r}] = None; from tools.cli import main; "
            f"sys.exit(main({argv!r}))")
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONPATH=REPO)
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stdout + r.stderr
    line = r.stderr.strip().splitlines()[-1]
    assert line.startswith(f"xformer {argv[0]}: needs the '{extra}' extra ({blocked} is not installed): "
                           f"pip install 'xformer-mocap[{extra}]'"), r.stderr
    assert "Traceback" not in r.stderr


def test_verify_stats_and_merge_show_a_bar_that_quiet_hides(tmp_path):
    jobs = tmp_path / "jobs"
    for i in range(2):
        r = cli("generate", "--out", jobs, "--num-samples", 40, "--job-index", i, "--job-count", 2, "--quiet",
                "samples_per_shard=10", "vertices=none")
        assert r.returncode == 0 and r.stderr == "", r.stderr
    for argv, bar in ((["merge", jobs], "merge:"), (["verify", jobs, "--no-model"], "verify:"),
                      (["stats", jobs, "--out", tmp_path / "s.png"], "stats:")):
        loud, quiet = cli(*argv), cli(*argv, "--quiet")
        assert loud.returncode == 0 and quiet.returncode == 0, loud.stderr + quiet.stderr
        assert bar in loud.stderr and "shard" in loud.stderr, (argv, loud.stderr)
        assert bar not in quiet.stderr, (argv, quiet.stderr)


def test_train_quiet_is_the_config_switch():
    loud, quiet = cli("train", "--config", "keypoint_mocap", "--print-config"), \
        cli("train", "--config", "keypoint_mocap", "--print-config", "--quiet")
    assert loud.returncode == 0 and quiet.returncode == 0, loud.stderr + quiet.stderr
    assert "progress: true" in loud.stdout and "progress: false" in quiet.stdout
    assert loud.stdout.replace("progress: true", "progress: false") == quiet.stdout


def test_a_file_of_no_known_layout_is_one_line_listing_them(tmp_path):
    bad = tmp_path / "detections.json"
    bad.write_text(json.dumps({"frames": [{"people": []}]}))
    r = cli("predict", "--keypoints", bad, "--out", tmp_path / "o")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
    for layout in ("COCO annotations", "COCO-WholeBody", "AlphaPose", "Halpe-26", "MMPose 1.x", "OpenPose"):
        assert layout in r.stderr, (layout, r.stderr)
    assert str(bad) in r.stderr and not (tmp_path / "o").exists()
