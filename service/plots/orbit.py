"""Orbit: the shaft centre path (x, y) from an orthogonal probe pair."""
from __future__ import annotations

import numpy as np

from service.plots.common import new_figure


def plot_orbit(x: np.ndarray, y: np.ndarray, *, scale: float = 1e6, unit: str = "um", title: str | None = None,
               ax=None):
    """Orbit of displacements ``x``, ``y`` [m], drawn in ``unit`` (x ``scale``); equal axes."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    if x.shape != y.shape or x.ndim != 1 or len(x) < 2:
        raise ValueError(f"orbit needs two equal 1-D arrays, got {x.shape} and {y.shape}")
    fig = None
    if ax is None:
        fig, (ax,) = new_figure(1, 1, (4.8, 4.8))
    ax.plot(x * scale, y * scale, lw=0.7)
    ax.plot(x[-1] * scale, y[-1] * scale, "o", ms=4, color="k")  # the newest sample
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(f"x [{unit}]")
    ax.set_ylabel(f"y [{unit}]")
    ax.grid(True, lw=0.3)
    ax.set_title(title or "orbit")
    return fig if fig is not None else ax.figure
