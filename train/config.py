"""Typed trainer configuration: dataclasses, YAML files and ``key.sub=value`` overrides.

A run is described by one :class:`RunConfig`.  It is built from (in order)
the dataclass defaults, a YAML file (``--config cfg.yaml``) and command-line
overrides such as ``optim.lr=3e-4`` or ``data.train.mocap.weight=0.5``
(values are parsed as YAML, so ``true``, ``1e-4``, ``[1, 2]`` work).

Every key is checked against the dataclasses: an unknown key or a value of
the wrong type raises :class:`ConfigError` naming the key (with a "did you
mean" hint) before anything is built, so a typo never trains for an hour
with a silently ignored setting.

Data sources are a mapping name -> :class:`SourceConfig` (so overrides can
address them by name); ``--data NAME=PATH[:WEIGHT]`` is a shorthand handled by
:func:`parse_data_spec`.  The data section's classes live with the pipeline that
reads them (:mod:`train.data.config`).

The network and the loss are typed too: ``model.xformer`` is a full
:class:`train.model.XFormerConfig` (the preset ``model.name`` with the given fields on
top, e.g. ``model.xformer.d_model=64``), ``model.lifter`` a
:class:`train.model.lifter.LifterConfig`, ``loss.weights`` a
:class:`train.model.losses.LossWeights`.  The checkpoint stores them as they are, and
``xformer eval`` / ``export`` rebuild the network from them in one step.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import yaml

from train.data.config import SOURCE_KINDS, AugmentConfig, DataConfig, SourceConfig, validate_data
from train.model.config import CONFIG_NAMES, XFormerConfig, get_config
from train.model.lifter import LifterConfig
from train.model.losses import LossWeights
from typed_config import ConfigError, apply_overrides, from_dict, to_dict, yaml_error

__all__ = [
    "ConfigError",
    "SourceConfig",
    "AugmentConfig",
    "DataConfig",
    "ModelConfig",
    "LossConfig",
    "OptimConfig",
    "ScheduleConfig",
    "TrainLoopConfig",
    "RunConfig",
    "load_config",
    "parse_data_spec",
    "config_to_dict",
    "config_from_dict",
    "SOURCE_KINDS",
    "LIFTER_NAMES",
    "XFormerConfig",
    "LifterConfig",
    "LossWeights",
]

#: model.name values of the MLP lifter peer (train/tasks/lifter_task.py)
LIFTER_NAMES = ("mlp-lifter",)

@dataclass
class ModelConfig:
    name: str = "keypoint-only"       # keypoint-only | small | large | keypoint-only-large | mlp-lifter | python
    body_model: str = "open"          # smpl_layer.BodyModel.load(...) argument
    keypoint_set: str = "coco17"
    #: the XFormer network (XFormer names): the preset ``name`` with the fields given here on top;
    #: filled in by :func:`config_from_dict`, so a loaded config always holds every field
    xformer: Optional[XFormerConfig] = None
    #: the MLP lifter (name mlp-lifter)
    lifter: Optional[LifterConfig] = None
    #: name python: ``package.module:function`` returning a :class:`train.tasks.task.Task`, and its arguments
    factory: str = ""
    args: Dict[str, Any] = field(default_factory=dict)
    init_from: str = ""               # checkpoint whose (matching) weights initialise the model
    #: image samples whose keypoint-branch input is the decoder's (detached) keypoints
    #: instead of the data's 2D, as at inference (0 = always the data's 2D)
    decoded_input_prob: float = 0.0


@dataclass
class LossConfig:
    """Weights of the loss terms (see train/model/losses.py); left-out terms keep their defaults."""

    #: ``vertex_levels`` takes a list (one weight per mesh level, finest first)
    weights: LossWeights = field(default_factory=LossWeights)


@dataclass
class OptimConfig:
    name: str = "adam"                # the paper: Adam; "adamw" also accepted
    lr: float = 1e-4                  # METRO/Graphormer practice (the paper gives none)
    weight_decay: float = 0.0
    betas: Tuple[float, float] = (0.9, 0.999)
    eps: float = 1e-8
    grad_clip: float = 1.0            # max global grad norm; 0 = off


@dataclass
class ScheduleConfig:
    name: str = "cosine"              # cosine | step | constant
    warmup_steps: int = 0
    min_lr_ratio: float = 0.01        # cosine floor as a fraction of lr
    step_every: int = 0               # step: decay every N steps
    gamma: float = 0.1
    #: steps: the cosine spans train.max_steps (bit-reproducible); time: it spans
    #: train.max_minutes of training (validation excluded), for fixed-time budgets
    horizon: str = "steps"


@dataclass
class TrainLoopConfig:
    max_steps: int = 1000
    max_minutes: float = 0.0          # stop (with a checkpoint) after this much time; 0 = off
    #: what train.max_minutes and the time-horizon schedule count: "wall" seconds, or "cpu" seconds
    #: of this process (all its threads), which other jobs on a shared machine do not consume
    clock: str = "wall"
    threads: int = 0                  # torch intra-op CPU threads of the training process; 0 = torch's default
    seed: int = 0
    out_dir: str = "runs/default"
    device: str = "auto"              # auto | cpu | cuda | cuda:N
    amp: bool = True                  # mixed precision, used only on CUDA
    ckpt_every: int = 500
    val_every: int = 500
    log_every: int = 20
    val_max_samples: int = 0          # 0 = the whole validation split
    best_metric: str = "pa_mpjpe"     # key of the validation metric (lower is better)
    num_visualize: int = 4            # samples in the prediction-vs-truth PNG (0 = none)
    progress: bool = True             # tqdm bar
    deterministic: bool = True


@dataclass
class RunConfig:
    data: DataConfig = field(default_factory=DataConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)
    train: TrainLoopConfig = field(default_factory=TrainLoopConfig)


MODEL_NAMES = tuple(CONFIG_NAMES) + LIFTER_NAMES + ("python",)


def resolve_model(model: Optional[dict]) -> dict:
    """The ``model`` section with its network config built: ``xformer`` from the preset ``name``
    (plus the section's fields), ``lifter`` likewise; a section for another kind of model fails."""
    m = dict(model or {})
    name = m.get("name", ModelConfig.name)
    if not isinstance(name, str) or name not in MODEL_NAMES:
        raise ConfigError(f"model.name: {name!r} is not one of {', '.join(MODEL_NAMES)}")
    own = "xformer" if name in CONFIG_NAMES else "lifter" if name in LIFTER_NAMES else "factory"
    for key in ("xformer", "lifter", "factory", "args"):
        if m.get(key) and key != own and not (own == "factory" and key == "args"):
            raise ConfigError(f"model.{key} is set but model.name is {name!r}: it would be ignored")
    if own == "xformer":
        m["xformer"] = from_dict(XFormerConfig, m.get("xformer") or {}, "model.xformer", base=get_config(name))
    elif own == "lifter":
        m["lifter"] = from_dict(LifterConfig, m.get("lifter") or {}, "model.lifter")
    elif not m.get("factory"):
        raise ConfigError("model.factory: name python needs package.module:function")
    return m


def config_from_dict(d: Optional[dict]) -> RunConfig:
    d = dict(d or {})
    d["model"] = resolve_model(d.get("model"))
    cfg = from_dict(RunConfig, d)
    validate(cfg)
    return cfg


config_to_dict = to_dict


def parse_data_spec(spec: str) -> Tuple[str, dict]:
    """``NAME=PATH[:WEIGHT]`` -> (name, {path, weight[, kind]}).

    ``NAME`` doubles as the kind when it is one of mocap/images/coco/memory
    (``mocap=DIR:0.5``), otherwise the kind is detected from the files.
    """
    if "=" not in spec:
        raise ConfigError(f"--data {spec!r}: expected NAME=PATH[:WEIGHT], e.g. mocap=shards/:0.5")
    name, rest = spec.split("=", 1)
    name = name.strip()
    if not name or not rest:
        raise ConfigError(f"--data {spec!r}: expected NAME=PATH[:WEIGHT]")
    out: Dict[str, Any] = {"path": rest}
    head, sep, tail = rest.rpartition(":")
    if sep and head:
        try:
            out = {"path": head, "weight": float(tail)}
        except ValueError:
            pass
    if name in SOURCE_KINDS:
        out["kind"] = name
    return name, out


# --- validation ------------------------------------------------------------------
def validate(cfg: RunConfig) -> None:
    validate_data(cfg.data)
    if cfg.optim.name.lower() not in ("adam", "adamw"):
        raise ConfigError(f"optim.name: {cfg.optim.name!r} is not adam or adamw")
    if cfg.optim.lr <= 0:
        raise ConfigError("optim.lr must be > 0")
    if cfg.schedule.name not in ("cosine", "step", "constant"):
        raise ConfigError(f"schedule.name: {cfg.schedule.name!r} is not cosine, step or constant")
    if cfg.schedule.horizon not in ("steps", "time"):
        raise ConfigError(f"schedule.horizon: {cfg.schedule.horizon!r} is not steps or time")
    if cfg.train.threads < 0:
        raise ConfigError(f"train.threads: {cfg.train.threads} is negative (0 = torch's default)")
    if cfg.train.clock not in ("wall", "cpu"):
        raise ConfigError(f"train.clock: {cfg.train.clock!r} is not wall or cpu")
    if cfg.schedule.horizon == "time" and cfg.train.max_minutes <= 0:
        raise ConfigError("schedule.horizon: time needs train.max_minutes > 0")
    if cfg.schedule.name == "step" and cfg.schedule.step_every < 1:
        raise ConfigError("schedule.step_every must be >= 1 for the step schedule")
    if cfg.train.max_steps < 1:
        raise ConfigError("train.max_steps must be >= 1")


def check_paths(cfg: RunConfig, splits=("train", "val")) -> None:
    """Fail early (before any training) on data paths that do not exist."""
    for split in splits:
        for name, src in getattr(cfg.data, split).items():
            if src.kind == "memory":
                continue
            if not Path(src.path).exists():
                raise ConfigError(f"data.{split}.{name}.path: {src.path!r} does not exist")
    if cfg.model.init_from and not Path(cfg.model.init_from).exists():
        raise ConfigError(f"model.init_from: {cfg.model.init_from!r} does not exist")


def load_config(path: Optional[str] = None, overrides: Optional[List[str]] = None,
                data_specs: Optional[List[str]] = None, val_specs: Optional[List[str]] = None) -> RunConfig:
    """YAML file (optional) + ``--data``/``--val`` shorthands + ``key=value`` overrides."""
    d: dict = {}
    if path:
        p = Path(path)
        if not p.exists():
            raise ConfigError(f"config file {path!r} does not exist")
        try:
            d = yaml.safe_load(p.read_text()) or {}
        except yaml.YAMLError as e:
            raise yaml_error(path, e) from None
        if not isinstance(d, dict):
            raise ConfigError(f"{path}: the top level must be a mapping")
        try:  # keys and types of the file alone, so that the message can name it
            from_dict(RunConfig, dict(d, model=resolve_model(d.get("model"))))
        except ConfigError as e:
            raise ConfigError(f"{path}: {e}") from None
    for split, specs in (("train", data_specs), ("val", val_specs)):
        if specs:
            d.setdefault("data", {})[split] = {}  # --data replaces the file's sources
            for s in specs:
                name, src = parse_data_spec(s)
                d["data"][split][name] = src
    d = apply_overrides(d, overrides or [])
    return config_from_dict(d)


def dump_config(cfg: RunConfig) -> str:
    return yaml.safe_dump(config_to_dict(cfg), sort_keys=False)
