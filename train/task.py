"""What the trainer trains: a network bound to its inputs, its loss and its predictions.

The trainer and the evaluator only talk to a :class:`Task`:

* ``task.model`` - the ``nn.Module`` (optimised, checkpointed, DDP-wrapped);
* ``task.forward(model, batch)`` - run ``model`` (maybe DDP-wrapped) on a batch;
* ``task.loss(outputs, batch)`` - ``(total, {term: tensor})``;
* ``task.predictions(outputs)`` - ``{branch: {"joints": (B,J,3), "vertices": (B,V,3) or None}}``
  in metres, root-relative (the evaluator computes MPJPE / PA-MPJPE / PVE on them);
* ``task.spec`` - a plain dict that :func:`train.build.build_task` turns back into
  the same task (stored in checkpoints, read by ``xformer eval`` / ``export``).

:class:`train.build.XFormerTask` binds the XFormer network; tests bind tiny stand-ins.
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
    #: names of the flip-able joints etc., used by the data pipeline (optional)
    flip_maps = None
    #: full-mesh indices of the vertices the loss reads from the data (None: no vertices);
    #: batched readers load only these
    vertex_index = None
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
