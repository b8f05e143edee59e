"""What the trainer trains: a network bound to its inputs, its loss and its predictions.

The trainer and the evaluator only talk to a :class:`Task`:

* ``task.model`` - the ``nn.Module`` (optimised, checkpointed, DDP-wrapped);
* ``task.forward(model, batch)`` - run ``model`` (maybe DDP-wrapped) on a batch;
* ``task.loss(outputs, batch)`` - ``(total, {term: tensor})``;
* ``task.predictions(outputs)`` - ``{branch: {"joints": (B,J,3), "vertices": (B,V,3) or None}}``
  in metres, root-relative (the evaluator computes MPJPE / PA-MPJPE / PVE on them);
* ``task.spec`` - a plain dict that :func:`train.tasks.spec.build_task` turns back into
  the same task (stored in checkpoints, read by ``xformer eval`` / ``export``).

:class:`train.tasks.xformer_task.XFormerTask` binds the XFormer network, :class:`train.tasks.lifter_task.LifterTask`
the MLP lifter peer; tests bind tiny stand-ins.  The class attributes below are what the
data pipeline (train/data/build.py) reads of a task; a task sets those that apply to it.
"""
from __future__ import annotations

from typing import Dict, Optional, Tuple

import torch
from torch import nn

__all__ = ["Task"]


class Task:
    model: nn.Module
    spec: Dict = {}
    #: joint used for root alignment in the metrics
    root_index: int = 0
    #: left/right permutations for flip augmentation (train.data.augment.FlipMaps; None: no flips)
    flip_maps = None
    #: full-mesh indices of the vertices the loss reads from the data (None: no vertices);
    #: batched readers load only these
    vertex_index = None
    #: the shapes the network expects of the data, checked against each shard's metadata
    #: (0: not checked); synthetic in-memory sources are made with them
    num_keypoints: int = 17
    num_joints: int = 24
    num_vertices: int = 0
    #: the body model the network was built with ("": not checked against the shards)
    body_name: str = ""
    body_sha256: str = ""
    #: train.model.BodyAssets of the network (keypoint and joint names for sources that map them)
    assets = None
    #: DDP must look for unused parameters (e.g. an image branch idle on image-less batches)
    ddp_find_unused: bool = False

    def to(self, device):
        self.model.to(device)
        return self

    def forward(self, model: nn.Module, batch: Dict):  # pragma: no cover - interface
        raise NotImplementedError

    def loss(self, outputs, batch: Dict) -> Tuple[torch.Tensor, Dict[str, torch.Tensor]]:  # pragma: no cover
        raise NotImplementedError

    def predictions(self, outputs) -> Dict[str, Dict[str, Optional[torch.Tensor]]]:  # pragma: no cover
        raise NotImplementedError
