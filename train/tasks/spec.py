"""Build the task (network + loss) from a config or a checkpoint's ``model_spec``.

A spec is a plain dict, stored in every checkpoint so that ``xformer eval`` /
``export`` rebuild exactly the trained network:

* ``{"kind": "xformer", "xformer": {...}, "body_model": "open", "keypoint_set": "coco17",
  "loss_weights": {...}, "decoded_input_prob": 0.0}`` - the XFormer network (every field of
  :class:`train.model.XFormerConfig`) and its losses (:class:`train.model.losses.LossWeights`);
* ``{"kind": "lifter", "lifter": {...}, ...}`` - the MLP lifter peer (:class:`train.model.lifter.LifterConfig`);
* ``{"kind": "python", "factory": "package.module:function", "args": {...}}``
  - any callable returning a :class:`train.tasks.task.Task` (custom networks, tests).

The body model is read here, once; the network only ever gets tensors.
"""
from __future__ import annotations

import importlib
from typing import Dict

from train.config import LIFTER_NAMES, ConfigError, RunConfig
from train.tasks.task import Task
from typed_config import to_dict

__all__ = ["build_task", "spec_from_config", "init_from_checkpoint"]


def spec_from_config(cfg: RunConfig) -> Dict:
    m = cfg.model
    if m.name == "python":
        return {"kind": "python", "factory": m.factory, "args": dict(m.args)}
    common = {"body_model": m.body_model, "keypoint_set": m.keypoint_set, "loss_weights": to_dict(cfg.loss.weights)}
    if m.name in LIFTER_NAMES:
        return {"kind": "lifter", "lifter": to_dict(m.lifter), **common}
    return {"kind": "xformer", "xformer": to_dict(m.xformer), **common, "decoded_input_prob": m.decoded_input_prob}


def build_task(spec: Dict, body=None) -> Task:
    kind = spec.get("kind")
    if kind in ("xformer", "lifter") and kind not in spec:
        # the network's whole config, never a preset to look up: a preset can change between versions
        raise ConfigError(f"model spec: no {kind!r} section (the network's config); written by an older "
                          f"version that stored a preset name and its changed fields")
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
