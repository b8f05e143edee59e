"""The standard held-out sets that the demo, the shipped checkpoint's card and ``xformer eval --heldout``
report: motion the training data never saw, each clean and with detector-like 2D errors.

* ``subjects``: the shipped CMU set's held-out subjects (split ``test``: other people, other
  capture sessions, other motions);
* ``procedural``: the procedural primitives sit / kick / turn (never in the demo's or the
  shipped checkpoint's training data);
* ``clips``: clips held out of the training subjects (split ``val``; same people and capture
  days as the training clips, so it overstates accuracy on new people: a second set, not the test).

Each set is framed like the training data's mean (no crop jitter). Its noisy copy is the same
command and seed with the detector-noise recipe on: the same samples (poses, cameras, targets),
only the input keypoints differ.
"""
from __future__ import annotations

from pathlib import Path
from typing import Dict, List, Sequence

from tools.generate_commands import DETECTOR_NOISE, generate_command

#: no crop jitter: held-out samples framed like the training data's mean
FRAMING = ("jitter.shift_px=0", "jitter.scale=[1,1]")
#: set name -> (its ``xformer generate`` source settings, its seed)
SETS = {
    "subjects": (("source.kind=cmu", "source.split=test"), 2),
    "procedural": (("source.primitives=sit,kick,turn", "source.procedural_seed=2"), 3),
    "clips": (("source.kind=cmu", "source.split=val"), 4),
}
#: what the demo and the card report, in this order
REPORTED = ("subjects", "procedural")
LABELS = {"subjects": "held-out subjects", "procedural": "held-out procedural", "clips": "held-out clips"}
NOISY_SUFFIX = "_noisy"


def set_names(sets: Sequence[str] = REPORTED) -> List[str]:
    """The evaluated names: each set, then its noisy copy (``subjects``, ``subjects_noisy``, ...)."""
    return [n for s in sets for n in (s, s + NOISY_SUFFIX)]


def generation_commands(root, samples: int, sets: Sequence[str] = REPORTED, workers: int = 2,
                        model: str = "open") -> Dict[str, List[str]]:
    """{name: ``xformer generate`` argv} of the clean and noisy copies of ``sets`` under ``root``."""
    root = Path(root)
    out = {}
    for s in sets:
        settings, seed = SETS[s]
        for name, noise in ((s, ()), (s + NOISY_SUFFIX, DETECTOR_NOISE)):
            out[name] = generate_command(root / name, samples, seed, settings + FRAMING + noise, workers, model)
    return out


def label(name: str) -> str:
    """``subjects_noisy`` -> ``held-out subjects, detector-like 2D``."""
    base = name[:-len(NOISY_SUFFIX)] if name.endswith(NOISY_SUFFIX) else name
    return f"{LABELS.get(base, base)}, {'detector-like' if name.endswith(NOISY_SUFFIX) else 'clean'} 2D"
