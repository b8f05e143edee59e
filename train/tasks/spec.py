"""Build the task (network + loss) from a config or a checkpoint's ``model_spec``.

A spec is a plain dict, stored in every checkpoint so that ``xformer eval`` /
``export`` rebuild exactly the trained network:

* ``{"kind": "xformer", "xformer": {...}, "body_model": "open", "keypoint_set": "coco17",
  "loss_weights": {...}, "decoded_input_prob": 0.0}`` - the XFormer network (every field of
  :class:`train.model.XFormerConfig`) and its losses (:class:`train.model.losses.LossWeights`);
* ``{"kind": "lifter", "lifter": {...}, ...}`` - the MLP lifter peer (:class:`train.model.lifter.LifterConfig`);
* ``{"kind": "python", "factory": "package.module:function", "args": {...}}``
  - any callable returning a :class:`train.tasks.task.Task` (custom networks, tests).

Checkpoints written before the network's config was stored whole hold a preset name and
its changed fields (``"config"`` and ``"overrides"``); :func:`upgrade_spec` turns them into
the form above, so they still load.  The body model is read here, once; the network only
ever gets tensors.
"""
from __future__ import annotations

import importlib
from typing import Dict

from train.config import LIFTER_NAMES, ConfigError, RunConfig
from train.tasks.task import Task
from typed_config import to_dict

__all__ = ["build_task", "spec_from_config", "upgrade_spec", "init_from_checkpoint"]


def spec_from_config(cfg: RunConfig) -> Dict:
    m = cfg.model
    if m.name == "python":
        return {"kind": "python", "factory": m.factory, "args": dict(m.args)}
    common = {"body_model": m.body_model, "keypoint_set": m.keypoint_set, "loss_weights": to_dict(cfg.loss.weights)}
    if m.name in LIFTER_NAMES:
        return {"kind": "lifter", "lifter": to_dict(m.lifter), **common}
    return {"kind": "xformer", "xformer": to_dict(m.xformer), **common, "decoded_input_prob": m.decoded_input_prob}


def upgrade_spec(spec: Dict) -> Dict:
    """A spec of the older form (preset ``config`` name + ``overrides``) in the current form; others as they are."""
    spec = dict(spec)
    kind = spec.get("kind", "xformer")
    if kind == "xformer" and "xformer" not in spec:
        from train.model import get_config

        overrides = dict(spec.pop("overrides", None) or {})
        try:
            spec["xformer"] = to_dict(get_config(spec.pop("config", "keypoint-only"), **overrides))
        except (KeyError, TypeError, ValueError) as e:
            raise ConfigError(f"model spec: {e}") from None
    elif kind == "lifter" and "lifter" not in spec:
        spec.pop("config", None)
        spec["lifter"] = dict(spec.pop("overrides", None) or {})
    spec["kind"] = kind
    return spec


def build_task(spec: Dict, body=None) -> Task:
    spec = upgrade_spec(spec)
    kind = spec["kind"]
    if kind == "xformer":
        from train.tasks.xformer_task import XFormerTask

        return XFormerTask(spec, body)
    if kind == "lifter":
        from train.tasks.lifter_task import LifterTask

        return LifterTask(spec, body)
    if kind == "python":
        target = spec.get("factory", "")
        mod, _, fn = target.partition(":")
        try:
            factory = getattr(importlib.import_module(mod), fn)
        except (ImportError, AttributeError, ValueError) as e:
            raise ConfigError(f"model factory {target!r}: {e}") from None
        task = factory(**dict(spec.get("args") or {}))
        task.spec = dict(spec)
        return task
    raise ConfigError(f"unknown model spec kind {kind!r}")


def init_from_checkpoint(task: Task, path: str) -> list:
    """Initialise from a checkpoint: the full state when it fits, else the keypoint side only."""
    from train.engine.checkpoint import load_checkpoint

    state = load_checkpoint(path)["model"]
    own = task.model.state_dict()
    from train.model.transfer import check_shapes, load_keypoint_state_dict

    try:
        if set(state) == set(own):
            check_shapes(own, state)
            task.model.load_state_dict(state)
            return sorted(state)
        return load_keypoint_state_dict(task.model, state)
    except (KeyError, ValueError) as e:
        why = e.args[0] if e.args else str(e)
        raise ConfigError(f"model.init_from: {path}: neither the whole network nor its keypoint side fits the "
                          f"configured model ({why}); give the model the checkpoint's model.xformer fields") from None
