"""Config: typed dataclasses, YAML + key=value overrides, clear start-up failures."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

from train.config import ConfigError, config_from_dict, load_config, parse_data_spec

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "train" / "configs"


def test_defaults_and_overrides(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("optim:\n  lr: 0.001\ndata:\n  train:\n    mocap: {path: /x, weight: 0.5}\n")
    cfg = load_config(str(f), ["optim.lr=3e-4", "train.max_steps=7", "data.train.mocap.weight=0.25",
                               "data.augment.flip_prob=0.5", "optim.betas=[0.8, 0.9]"])
    assert cfg.optim.lr == 3e-4 and cfg.train.max_steps == 7
    assert cfg.data.train["mocap"].weight == 0.25 and cfg.data.train["mocap"].path == "/x"
    assert cfg.data.augment.flip_prob == 0.5 and cfg.optim.betas == (0.8, 0.9)
    assert cfg.optim.name == "adam"  # the paper's optimiser


@pytest.mark.parametrize("override, words", [
    ("optim.lrr=1", ["optim.lrr", "did you mean 'optim.lr'"]),
    ("trian.max_steps=1", ["trian", "train"]),
    ("train.max_steps=abc", ["train.max_steps", "integer"]),
    ("data.train.mocap.wieght=1", ["data.train.mocap.wieght", "weight"]),
    ("optim.name=sgd", ["optim.name", "adam"]),
    ("noequals", ["key.sub=value"]),
    # the typed model and loss sections
    ("model.overrides={d_model: 32}", ["unknown config key 'model.overrides'", "xformer"]),
    ("model.xformer.d_modle=32", ["model.xformer.d_modle", "did you mean 'model.xformer.d_model'"]),
    ("model.xformer.num_heads=3", ["model.xformer", "divisible"]),
    ("loss.weights.jionts=1", ["loss.weights.jionts", "joints"]),
    ("loss.weights.vertex_levels=[1, x]", ["loss.weights.vertex_levels[1]", "number"]),
    ("model.name=nope", ["model.name", "keypoint-only"]),
])
def test_bad_keys_and_values_fail_clearly(override, words):
    with pytest.raises(ConfigError) as e:
        load_config(None, ["data.train.mocap.path=/x", override])
    for w in words:
        assert w in str(e.value)


def test_data_specs():
    assert parse_data_spec("mocap=/a/b:0.5") == ("mocap", {"path": "/a/b", "weight": 0.5, "kind": "mocap"})
    assert parse_data_spec("amass=/a/b") == ("amass", {"path": "/a/b"})
    assert parse_data_spec("coco=C:/x") == ("coco", {"path": "C:/x", "kind": "coco"})
    cfg = load_config(None, [], ["mocap=/m:0.7", "images=/i:0.3"], ["mocap=/v"])
    assert {k: v.weight for k, v in cfg.data.train.items()} == {"mocap": 0.7, "images": 0.3}
    assert cfg.data.val["mocap"].path == "/v"
    with pytest.raises(ConfigError):
        parse_data_spec("nopath")


def test_ready_configs_load():
    for name in ("keypoint_mocap", "small_mixed", "large_mixed"):
        cfg = load_config(str(CONFIGS / f"{name}.yaml"))
        assert cfg.data.train and cfg.train.max_steps > 0
    assert load_config(str(CONFIGS / "keypoint_mocap.yaml")).model.name == "keypoint-only"


def test_round_trip():
    from train.config import config_to_dict

    cfg = config_from_dict({"data": {"train": {"a": {"path": "p", "augment": {"flip_prob": 0.5}}}}})
    assert config_from_dict(config_to_dict(cfg)) == cfg


def _cli(args, cwd):
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "tools.cli", "train"] + args, cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)


def test_cli_fails_at_startup_before_training(tmp_path):
    out = tmp_path / "run"
    r = _cli(["--config", "keypoint_mocap", "--data", f"mocap={tmp_path}/missing", f"train.out_dir={out}"], tmp_path)
    assert r.returncode == 2 and "does not exist" in r.stderr and "missing" in r.stderr
    assert not out.exists()
    r = _cli(["--config", "keypoint_mocap", "train.max_stepz=3", f"train.out_dir={out}"], tmp_path)
    assert r.returncode == 2 and "train.max_stepz" in r.stderr and "max_steps" in r.stderr
    assert not out.exists()


def test_cli_resume_continues_a_run(tmp_path):
    base = ["model.name=python", "model.factory=train_stubs:stub_task", "data.train.m.kind=memory",
            "data.train.m.num_samples=32", "data.batch_size=4", "train.ckpt_every=3", "train.val_every=0",
            "train.progress=false", "train.log_every=1", f"train.out_dir={tmp_path / 'run'}"]
    env_path = f"{ROOT}:{ROOT / 'tests'}"
    run = lambda args: subprocess.run([sys.executable, "-m", "tools.cli", "train"] + args, cwd=tmp_path,  # noqa: E731
                                      env=dict(os.environ, PYTHONPATH=env_path, OMP_NUM_THREADS="1"),
                                      capture_output=True, text=True, timeout=120)
    r = run(base + ["train.max_steps=3"])
    assert r.returncode == 0, r.stderr
    r = run(base + ["--resume", "train.max_steps=6"])  # an override right after --resume is not a path
    assert r.returncode == 0, r.stderr
    assert "stopped at step 6" in r.stdout
    rows = (tmp_path / "run" / "train.csv").read_text().strip().splitlines()
    assert [int(x.split(",")[0]) for x in rows[1:]] == [1, 2, 3, 4, 5, 6]


# --- the network and the loss: typed sections, stored whole in the checkpoint --------------
def test_model_and_loss_sections_are_typed():
    from train.config import LossWeights, XFormerConfig
    from train.model import get_config

    cfg = load_config(str(CONFIGS / "keypoint_mocap.yaml"), ["model.xformer.d_model=32", "loss.weights.joints=5"])
    x = cfg.model.xformer
    assert isinstance(x, XFormerConfig) and x.d_model == 32 and x.mesh_sizes == (216, 54)
    assert x.use_image is False and x.use_image == get_config("keypoint-only").use_image  # the preset under it
    assert isinstance(cfg.loss.weights, LossWeights)
    assert cfg.loss.weights.vertex_levels == (0.0, 1.0, 1.0) and cfg.loss.weights.joints == 5.0
    assert cfg.loss.weights.proj == LossWeights().proj  # terms the file leaves out keep their defaults
    lifter = load_config(str(CONFIGS / "lifter_mocap.yaml"), ["model.lifter.width=64"]).model
    assert lifter.lifter.width == 64 and lifter.xformer is None


def test_a_section_for_another_kind_of_model_fails():
    with pytest.raises(ConfigError, match="model.xformer is set but model.name is 'mlp-lifter'"):
        load_config(None, ["data.train.mocap.path=/x", "model.name=mlp-lifter", "model.xformer.d_model=8"])


def test_network_and_loss_round_trip_through_a_checkpoint(tmp_path):
    """Config -> spec -> checkpoint file -> task: the same network and loss, rebuilt in one step."""
    from train.config import config_to_dict
    from train.engine.checkpoint import load_checkpoint, model_spec, save_checkpoint
    from train.tasks.spec import build_task, spec_from_config

    cfg = load_config(str(CONFIGS / "keypoint_mocap.yaml"),
                      ["model.xformer.d_model=16", "model.xformer.num_heads=2", "model.xformer.gcn_hidden=8",
                       "model.xformer.gcn_blocks=1", "loss.weights.joints=7"])
    task = build_task(spec_from_config(cfg))
    path = save_checkpoint(tmp_path / "c.pt", {"model": task.model.state_dict(), "model_spec": task.spec,
                                               "config": config_to_dict(cfg)})
    ck = load_checkpoint(path)
    again = build_task(model_spec(ck, path))
    again.model.load_state_dict(ck["model"])
    assert again.xcfg == cfg.model.xformer and again.loss_fn.weights == cfg.loss.weights
    assert config_from_dict(ck["config"]) == cfg


@pytest.mark.parametrize("kind", ["xformer", "lifter"])
def test_a_spec_without_the_network_config_is_refused_by_name(kind):
    """A spec that names a preset and its changed fields, not the whole network config, is refused."""
    from train.tasks.spec import build_task

    old = {"kind": kind, "config": "keypoint-only", "overrides": {"d_model": 16}, "body_model": "open"}
    with pytest.raises(ConfigError, match=f"model spec: no '{kind}' section .*written by an older version"):
        build_task(old)
