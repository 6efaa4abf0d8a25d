"""Shared helpers: figure creation and saving."""
from __future__ import annotations

from pathlib import Path

from schemas.optional import require

matplotlib = require("matplotlib")
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402 (after matplotlib.use)
from matplotlib.figure import Figure  # noqa: E402

# One palette for groups (reference, fault, ...) so the CLI, the figures and the README agree.
GROUP_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf")


def new_figure(ncols: int = 1, nrows: int = 1, size: tuple[float, float] | None = None) -> tuple[Figure, list]:
    """A figure and a flat list of its axes."""
    size = size or (5.2 * ncols, 4.4 * nrows)
    fig, axes = plt.subplots(nrows, ncols, figsize=size, squeeze=False, layout="constrained")
    return fig, list(axes.ravel())


def save(fig: Figure, out: str | Path, dpi: int = 130) -> Path:
    """Write ``fig`` to ``out`` (format from the suffix: png, svg, pdf), creating the folder; close it."""
    out = Path(out)
    if out.suffix.lower() not in (".png", ".svg", ".pdf", ".jpg", ".jpeg"):
        raise ValueError(f"output {out} must end in .png, .svg, .pdf or .jpg")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out
