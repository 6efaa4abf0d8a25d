"""Waterfall: power spectrum of a displacement record vs running speed (or time).

Welch-averaged short-time spectra: the record is cut into segments of ``nperseg`` samples
(``overlap`` fraction shared), each Hann-windowed and transformed,

    P_k(f) = |sum_n w_n x_{k,n} e^{-j 2 pi f n / fs}|^2 / (fs sum_n w_n^2)   [unit^2/Hz],

and each segment is tagged with the mean speed over it. A complex input ``x + j y`` gives the
two-sided spectrum: positive frequencies are forward whirl, negative backward (seed Fig. 5).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from service.plots.common import new_figure


@dataclass
class Waterfall:
    freqs_hz: np.ndarray  # (F,) ascending; negative = backward whirl for complex input
    speed_rpm: np.ndarray  # (K,) mean speed per segment
    t_s: np.ndarray  # (K,) segment centre time [s]
    psd: np.ndarray  # (K, F) [unit^2/Hz]


def spectrum_vs_speed(x: np.ndarray, fs: float, speed_rpm: np.ndarray | None = None, nperseg: int = 512,
                      overlap: float = 0.5) -> Waterfall:
    """Short-time PSD of ``x`` (real or complex, 1-D) sampled at ``fs`` [Hz].

    ``speed_rpm``: per-sample speed (same length as x), averaged over each segment; None gives zeros
    (plot against time then)."""
    x = np.asarray(x)
    if x.ndim != 1:
        raise ValueError(f"waterfall input must be 1-D, got shape {x.shape}")
    if not fs > 0:
        raise ValueError(f"fs must be positive [Hz], got {fs}")
    if not 0 <= overlap < 1:
        raise ValueError(f"overlap must be in [0, 1), got {overlap}")
    if len(x) < nperseg:
        raise ValueError(f"record of {len(x)} samples is shorter than one segment ({nperseg})")
    noverlap = int(round(overlap * nperseg))
    is_complex = np.iscomplexobj(x)
    f, t, S = signal.spectrogram(x, fs, window="hann", nperseg=nperseg, noverlap=noverlap,
                                 return_onesided=not is_complex, scaling="density", mode="psd")
    if is_complex:
        order = np.argsort(f)
        f, S = f[order], S[order]
    step = nperseg - noverlap
    starts = np.arange(S.shape[1]) * step
    if speed_rpm is None:
        rpm = np.zeros(len(starts))
    else:
        speed_rpm = np.asarray(speed_rpm, float)
        if speed_rpm.shape != x.shape:
            raise ValueError(f"speed has shape {speed_rpm.shape}, signal {x.shape}")
        csum = np.concatenate(([0.0], np.cumsum(speed_rpm)))
        rpm = (csum[starts + nperseg] - csum[starts]) / nperseg
    return Waterfall(freqs_hz=f, speed_rpm=rpm, t_s=t, psd=S.T)


def plot_waterfall(wf: Waterfall, *, against: str = "speed", harmonics: tuple[int, ...] = (1, 2),
                   fmax: float | None = None, title: str | None = None, db_range: float = 60.0, unit: str = "m"):
    """Colour map of 10 log10(PSD) with frequency across and speed (or time) up; k X lines dashed."""
    if against not in ("speed", "time"):
        raise ValueError(f"against must be 'speed' or 'time', not {against!r}")
    fig, (ax,) = new_figure(1, 1, (7.5, 5.0))
    y = wf.speed_rpm if against == "speed" else wf.t_s
    db = 10 * np.log10(np.maximum(wf.psd, np.finfo(float).tiny))
    top = np.nanmax(db)
    # Sorting rows by speed lets a coastdown share the picture with its startup.
    order = np.argsort(y, kind="stable")
    mesh = ax.pcolormesh(wf.freqs_hz, y[order], db[order], shading="nearest", cmap="viridis",
                         vmin=top - db_range, vmax=top, rasterized=True)
    fig.colorbar(mesh, ax=ax, label=f"PSD [dB re 1 {unit}^2/Hz]")
    if against == "speed":
        rpm = np.linspace(max(y.min(), 1e-9), y.max(), 50)
        f_edge = fmax if fmax is not None else wf.freqs_hz.max()
        for k in harmonics:
            for sgn in ((1, -1) if wf.freqs_hz.min() < 0 else (1,)):
                ax.plot(sgn * k * rpm / 60.0, rpm, "w--", lw=0.8)
            at = min(rpm[-1], f_edge * 60.0 / k)  # where the k X line leaves the plot
            ax.annotate(f"{k}X", (k * at / 60.0, at), color="w", fontsize=9, ha="right", va="top",
                        xytext=(-4, -2), textcoords="offset points")
        ax.set_ylabel("running speed [rpm]")
    else:
        ax.set_ylabel("time [s]")
    if fmax is not None:
        ax.set_xlim(-fmax if wf.freqs_hz.min() < 0 else 0, fmax)
    ax.set_xlabel("frequency [Hz]" + (" (negative: backward whirl)" if wf.freqs_hz.min() < 0 else ""))
    ax.set_title(title or "waterfall")
    return fig
