"""Which torch device a command runs on: ``cpu`` (the default), ``cuda[:N]`` or ``mps`` where this torch has them."""
from __future__ import annotations

import torch

__all__ = ["DEVICE_CHOICES", "DeviceError", "resolve_device"]

DEVICE_CHOICES = "cpu, cuda, cuda:N, mps"


class DeviceError(ValueError):
    """A device this torch build or machine does not have; the message says which to use instead."""


def _mps_available() -> bool:
    mps = getattr(torch.backends, "mps", None)
    return bool(mps is not None and mps.is_available())


def resolve_device(name: str) -> torch.device:
    """``name`` as a torch.device, checked against what this torch and machine have."""
    try:
        dev = torch.device(name)
    except (RuntimeError, TypeError) as e:
        raise DeviceError(f"--device {name!r}: not a device name ({DEVICE_CHOICES})") from e
    if dev.type == "cpu":
        return dev
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            built = "was built without CUDA" if torch.version.cuda is None else "sees no CUDA GPU"
            raise DeviceError(f"--device {name}: this torch ({torch.__version__}) {built}; use --device cpu")
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise DeviceError(f"--device {name}: only {torch.cuda.device_count()} CUDA device(s) here")
        return dev
    if dev.type == "mps":
        if not _mps_available():
            raise DeviceError(f"--device {name}: this torch ({torch.__version__}) has no usable MPS "
                              "(Apple GPU) backend here; use --device cpu")
        return dev
    raise DeviceError(f"--device {name}: not supported ({DEVICE_CHOICES})")
