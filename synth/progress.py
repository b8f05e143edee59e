"""The progress bars of long commands: tqdm on stderr, off with ``enabled=False`` (the CLI's ``--quiet``)."""
from __future__ import annotations

import sys
from typing import Iterable, Optional

__all__ = ["progress_bar"]


def progress_bar(iterable: Optional[Iterable] = None, total: Optional[int] = None, desc: str = "",
                 unit: str = "it", enabled: bool = True):
    """A tqdm bar over ``iterable`` (or updated by hand with ``total``); a no-op bar when not ``enabled``.

    stderr keeps stdout for results; ``mininterval`` keeps logs of redirected runs short."""
    from tqdm import tqdm

    return tqdm(iterable, total=total, desc=desc, unit=unit, disable=not enabled, file=sys.stderr,
                dynamic_ncols=True, mininterval=1.0, leave=False)
