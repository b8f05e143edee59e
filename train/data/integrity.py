"""Bad data files: collected over all sources at start-up, and read errors during a run.

* :class:`DataChecks` travels through the construction of every source of a
  run: each adds the files that failed its start-up check
  (:func:`synth.shards.check.scan`, the COCO checks), and :meth:`DataChecks.finish`
  then stops the run with one message naming all of them, or, with
  ``skip_bad``, reports which files and how many samples were dropped.
* :class:`DataReadError` is what a source raises when a sample cannot be read
  later (a file changed or broke under a running job): the message names the
  file and the sample.  Raised in a DataLoader worker it reaches the main
  process wrapped in torch's traceback text; :func:`read_error_message` gets
  the one line back.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import List, Tuple

from typed_config import ConfigError

__all__ = ["DataChecks", "DataReadError", "read_error_message"]

MAX_LISTED = 50  # files named in the message (a folder of missing images could list thousands)


class DataReadError(RuntimeError):
    """A sample could not be read; the message names the file and the sample."""


def read_error_message(e: BaseException) -> str:
    """The one-line message of a read error, also when a DataLoader worker re-raised it."""
    text = str(e).strip()
    if "Original Traceback" in text:  # torch.utils.data re-raises worker errors as type(msg-with-traceback)
        last = text.splitlines()[-1]
        _, sep, msg = last.partition(": ")
        return msg if sep else last
    return text.splitlines()[0] if text else type(e).__name__


@dataclass
class DataChecks:
    """Start-up checks of a run's data: ``skip_bad`` drops bad files instead of stopping."""

    skip_bad: bool = False
    sha256: str = "auto"              # synth.shards.check.SHA256_MODES
    bad: List[Tuple[str, object]] = field(default_factory=list)   # (where, BadFile)
    empty: List[str] = field(default_factory=list)                # sources with nothing usable left
    log: object = None

    def add(self, where: str, bad_files) -> None:
        self.bad += [(where, b) for b in bad_files]

    def has_bad(self, where: str) -> bool:
        return any(w == where for w, _ in self.bad)

    def finish(self) -> None:
        """Raise one :class:`ConfigError` for every bad file (unless ``skip_bad``); log what was dropped."""
        if not self.bad:
            return
        samples = sum(getattr(b, "samples", None) or 0 for _, b in self.bad)
        held = f", {samples} samples" if samples else ""
        listed = [f"{w}: {b}" for w, b in self.bad]
        if len(listed) > MAX_LISTED:
            listed = listed[:MAX_LISTED] + [f"... and {len(listed) - MAX_LISTED} more"]
        # one bad file: one line; several: one message, a line per file
        files = listed[0] if len(self.bad) == 1 else "\n  " + "\n  ".join(listed)
        if not self.skip_bad:
            raise ConfigError(f"{len(self.bad)} bad data file(s){held}, nothing done (--skip-bad drops them "
                              f"and goes on): {files}")
        if self.empty:
            raise ConfigError(f"no usable data left in {', '.join(self.empty)} after dropping "
                              f"{len(self.bad)} bad file(s): {files}")
        log = self.log or logging.getLogger(__name__).warning
        log(f"--skip-bad: dropped {len(self.bad)} bad data file(s){held}: {files}")
