"""Campbell diagram: natural frequencies vs running speed, with the k X excitation lines.

Model curves (from the rotor model's modal analysis) are lines; identified poles are points with
3-sigma error bars in f (``3 f_sd``). A mode crossing k X is a potential resonance.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from service.plots.common import GROUP_COLOURS, new_figure

MEASURED_COLOURS = ("k", "0.5", "#8c564b", "#e377c2")  # apart from the model curves' palette


def plot_campbell(*, model_rpm: np.ndarray | None = None, model_f_hz: np.ndarray | None = None,
                  model_labels: Sequence[str] | None = None, measured: Mapping[str, Sequence[Mapping]] | None = None,
                  harmonics: tuple[int, ...] = (1, 2), rpm_max: float | None = None, f_max: float | None = None,
                  sigma: float = 3.0, title: str | None = None):
    """``model_f_hz`` (speeds, modes) [Hz] at ``model_rpm`` (speeds,); ``measured``: label -> poles
    (dicts with ``speed_rpm``, ``f_hz``, ``f_sd``). At least one of the two must be given."""
    if model_f_hz is None and not measured:
        raise ValueError("nothing to draw: give model curves, measured poles or both")
    fig, (ax,) = new_figure(1, 1, (7.0, 5.0))
    top_rpm = 0.0
    if model_f_hz is not None:
        rpm = np.asarray(model_rpm, float)
        f = np.asarray(model_f_hz, float).reshape(len(rpm), -1)
        for m in range(f.shape[1]):
            lab = model_labels[m] if model_labels is not None else f"model mode {m + 1}"
            ax.plot(rpm, f[:, m], "-", lw=1.5, color=GROUP_COLOURS[m % len(GROUP_COLOURS)], label=lab)
        top_rpm = max(top_rpm, float(rpm.max()))
    for i, (label, poles) in enumerate((measured or {}).items()):
        if not poles:
            continue
        s = np.array([p["speed_rpm"] for p in poles], float)
        fh = np.array([p["f_hz"] for p in poles], float)
        sd = np.array([p.get("f_sd", np.nan) for p in poles], float)
        ax.errorbar(s, fh, yerr=sigma * np.nan_to_num(sd), fmt="o", ms=3, lw=0.6, capsize=0,
                    color=MEASURED_COLOURS[i % len(MEASURED_COLOURS)], label=f"{label} (+-{sigma:g} sd)")
        top_rpm = max(top_rpm, float(s.max()))
    top_rpm = rpm_max or top_rpm or 1.0
    rr = np.array([0.0, top_rpm])
    f_top = f_max or max(k * top_rpm / 60.0 for k in harmonics)
    for k in harmonics:
        ax.plot(rr, k * rr / 60.0, "k--", lw=0.8)
        at = min(top_rpm, f_top * 60.0 / k)  # where the k X line leaves the plot
        ax.annotate(f"{k}X", (at, k * at / 60.0), fontsize=9, ha="right", va="top", xytext=(-4, -2), textcoords="offset points")
    ax.set_xlim(0, top_rpm)
    ax.set_ylim(0, f_max) if f_max else ax.set_ylim(bottom=0)
    ax.set_xlabel("running speed [rpm]")
    ax.set_ylabel("frequency [Hz]")
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=8, loc="upper left")
    ax.set_title(title or "Campbell diagram")
    return fig
