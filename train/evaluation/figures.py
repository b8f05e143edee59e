"""Headless matplotlib for the trainer's plots: the Agg backend, and saving a figure."""
from pathlib import Path


def pyplot():
    """matplotlib.pyplot on the Agg backend (no display on training machines)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path, dpi=100):
    """Write ``fig`` to ``path`` atomically (parents created; format from the suffix), close it, return the path."""
    from synth.atomic_io import atomic_open

    path = Path(path)
    with atomic_open(path, "wb") as f:
        fig.savefig(f, format=path.suffix.lstrip(".").lower() or "png", dpi=dpi)
    pyplot().close(fig)
    return path
