"""Headless matplotlib for the trainer's plots: the Agg backend, and saving a figure."""
from pathlib import Path


def pyplot():
    """matplotlib.pyplot on the Agg backend (no display on training machines)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path, dpi=100):
    """Write ``fig`` to ``path`` (parents created), close it, return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
    return path
