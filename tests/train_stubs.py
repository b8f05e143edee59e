"""Tiny stand-ins for the trainer tests: a keypoint MLP bound as a Task, in-memory data."""
from typing import Optional

import torch
from torch import nn

from train.config import config_from_dict
from train.data.memory import MemorySource, synthetic_keypoint_samples
from train.data.mixing import MixedDataset
from train.tasks.task import Task


def model_spec_for(model: dict, loss_weights: Optional[dict] = None) -> dict:
    """The model spec ``xformer train`` stores for a config's ``model`` section (and ``loss.weights``)."""
    from train.tasks.spec import spec_from_config

    return spec_from_config(config_from_dict({"model": model, "loss": {"weights": dict(loss_weights or {})}}))


class StubNet(nn.Module):
    def __init__(self, k=17, j=24, hidden=32, dropout=0.1):
        super().__init__()
        self.j = j
        self.net = nn.Sequential(nn.Linear(3 * k, hidden), nn.ReLU(), nn.Dropout(dropout), nn.Linear(hidden, 3 * j))

    def forward(self, keypoints):
        return self.net(keypoints.flatten(1)).view(-1, self.j, 3)


class StubTask(Task):
    """Plain mean L1 on joints (masked by has_3d like the real losses)."""

    def __init__(self, k=17, j=24, dropout=0.1):
        self.model = StubNet(k, j, dropout=dropout)
        self.spec = {"kind": "stub", "k": k, "j": j}

    def forward(self, model, batch):
        return model(batch["keypoints_2d"])

    def loss(self, out, batch):
        m = batch["has_3d"][:, None, None]
        l1 = ((out - batch["joints_3d"]).abs() * m).sum() / (m.sum() * out.shape[1] * 3).clamp(min=1)
        return l1, {"l_joints": l1.detach()}

    def predictions(self, out):
        return {"kp": {"joints": out, "vertices": None}}


def memory_dataset(n=64, seed=0, sources=1, weights=None):
    srcs = [MemorySource(synthetic_keypoint_samples(n, seed=seed + i), name=f"mem{i}") for i in range(sources)]
    return MixedDataset(srcs, weights=weights)


def stub_config(tmp_path, **train):
    d = {"data": {"batch_size": 8, "epoch_samples": 64},
         "optim": {"lr": 1e-3},
         "train": dict(dict(max_steps=10, out_dir=str(tmp_path), ckpt_every=5, val_every=0,
                            log_every=1, progress=False, num_visualize=0), **train)}
    return config_from_dict(d)


class OracleNet(nn.Module):
    """Looks the input keypoints up in a table of a data set and returns that sample's ground truth."""

    def __init__(self, inputs, joints, vertices):
        super().__init__()
        self.register_buffer("inputs", inputs)
        self.register_buffer("joints", joints)
        self.register_buffer("vertices", vertices)
        self.fudge = nn.Parameter(torch.zeros(()))

    def forward(self, keypoints):
        d = torch.cdist(keypoints.flatten(1), self.inputs.flatten(1))
        i = d.argmin(1)
        return self.joints[i] + self.fudge, self.vertices[i] + self.fudge


class OracleTask(Task):
    def __init__(self, path, clean_input=False):
        from train.data.shard_source import MocapSource

        src = MocapSource(path, clean_input=clean_input)
        s = [src.get(i) for i in range(len(src))]
        stack = lambda k: torch.from_numpy(__import__("numpy").stack([x[k] for x in s]))  # noqa: E731
        self.model = OracleNet(stack("keypoints_2d"), stack("joints_3d"), stack("vertices"))

    def forward(self, model, batch):
        return model(batch["keypoints_2d"])

    def loss(self, out, batch):  # pragma: no cover - not trained
        return out[0].sum() * 0, {}

    def predictions(self, out):
        p = {"joints": out[0], "vertices": out[1]}
        return {"kp": p, "fused": p}


def oracle_task(path, clean_input=False):
    return OracleTask(path, clean_input)


def stub_task(k=17, j=24, dropout=0.0):
    """Factory for ``model.name=python`` (e.g. a torchrun smoke test with kind: memory data)."""
    return StubTask(k, j, dropout)


class SlowStubTask(StubTask):
    """StubTask that sleeps in every forward (``delay`` s training, ``val_delay`` s evaluation): a run
    slow enough to be signalled mid-run; the sleep touches no random state."""

    def __init__(self, delay=0.0, val_delay=0.0, dropout=0.1):
        super().__init__(dropout=dropout)
        self.delay, self.val_delay = float(delay), float(val_delay)

    def forward(self, model, batch):
        import time

        time.sleep(self.delay if model.training else self.val_delay)
        return super().forward(model, batch)


def slow_stub_task(delay=0.0, val_delay=0.0, dropout=0.1):
    """Factory for ``model.name=python`` runs that a test stops with a signal."""
    return SlowStubTask(delay, val_delay, dropout)
