"""Keyphasor -> shaft angle: once-per-turn pulses in, angle [rad] and speed per sample out.

The rising edge of each pulse marks angle ``2 pi i`` (i = turn count); between edges the angle is
interpolated linearly in time (constant speed within one turn), so ``cos(k angle)`` and
``sin(k angle)`` are the k-th order regressors of the ARX model (seed Table 2, phase marker input).

Edges: the pulse train is thresholded half way between its 1st and 99th percentile with hysteresis
(re-armed only after falling below the quarter level), the crossing time interpolated between
samples, so any amplitude and polarity of offset works. The period sequence is checked against a
running median of its neighbours: a gap of about 2 (3, ...) periods is a missing pulse (the turns in
between are inserted evenly and flagged ``missing_pulse``); an edge that splits one period into two
short ones is an extra pulse (dropped, flagged ``extra_pulse``). Fewer than two edges: no angle
(``no_keyphasor``). Before the first and after the last edge the angle is extrapolated by at most one
period at the adjacent speed; beyond that it is nan.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Keyphasor", "rising_edges", "keyphasor_angle", "window_speed_rpm", "window_flags", "smooth_edges"]


@dataclass
class Keyphasor:
    angle: np.ndarray            # (N,) shaft angle [rad], cumulative (2 pi per turn), nan where unknown
    speed_rpm: np.ndarray        # (N,) running speed [rpm], nan where unknown
    edges: np.ndarray            # accepted (and inserted) edge times [samples, fractional]
    missing: int = 0             # turns inserted for missing pulses
    extra: int = 0               # edges dropped as extra pulses
    inserted: np.ndarray = field(default_factory=lambda: np.zeros(0))  # times of inserted edges [samples]
    dropped: np.ndarray = field(default_factory=lambda: np.zeros(0))   # times of dropped edges [samples]
    flags: list = field(default_factory=list)   # subset of "no_keyphasor", "missing_pulse", "extra_pulse"


def rising_edges(key: np.ndarray, level: float | None = None, hysteresis: float = 0.25) -> np.ndarray:
    """Fractional sample times of rising crossings of ``level`` (default half way between the 1st
    and 99th percentile); a new edge needs the signal to fall below ``level - hysteresis * span``
    first. Non-finite samples never trigger."""
    k = np.asarray(key, float)
    fin = np.isfinite(k)
    if fin.sum() < 2:
        return np.zeros(0)
    lo, hi = np.percentile(k[fin], [1, 99])
    span = hi - lo
    if not span > 0:
        return np.zeros(0)
    lev = (lo + hi) / 2 if level is None else float(level)
    arm_level = lev - hysteresis * span
    kk = np.where(fin, k, -np.inf)
    above = kk >= lev
    cand = np.flatnonzero(~above[:-1] & above[1:]) + 1  # first sample at/above level
    if cand.size == 0:
        return np.zeros(0)
    # hysteresis: accept a candidate only if the signal went below arm_level since the last edge
    below = np.flatnonzero(kk < arm_level)
    edges = []
    last = -1
    for c in cand:
        if last >= 0:
            j = np.searchsorted(below, last)
            if j >= below.size or below[j] >= c:
                continue
        elif below.size == 0 or below[0] >= c:
            continue
        a, b = kk[c - 1], kk[c]
        frac = (lev - a) / (b - a) if np.isfinite(a) and b != a else 1.0
        edges.append(c - 1 + float(np.clip(frac, 0.0, 1.0)))
        last = c
    return np.asarray(edges)


def _running_median(d: np.ndarray, half: int = 3, exclude_self: bool = False) -> np.ndarray:
    out = np.empty(d.size)
    for i in range(d.size):
        lo, hi = max(0, i - half), min(d.size, i + half + 1)
        seg = np.r_[d[lo:i], d[i + 1:hi]] if exclude_self else d[lo:hi]
        out[i] = np.median(seg) if seg.size else d[i]
    return out


def _clean_periods(edges: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Drop extra edges and fill missing turns (see module doc): (edges, dropped, inserted)."""
    e = np.asarray(edges, float)
    dropped, inserted = [], []
    while e.size >= 3:
        d = np.diff(e)
        ref = _running_median(d)
        short = np.flatnonzero(d < (1 - tol) * ref)
        if short.size == 0:
            break
        i = int(short[0])
        # merge the short interval with the neighbour that restores one period best
        options = []
        if i + 1 < d.size:
            options.append((abs(d[i] + d[i + 1] - ref[i]), i + 1))
        if i > 0:
            options.append((abs(d[i - 1] + d[i] - ref[i]), i))
        k = min(options)[1]
        dropped.append(e[k])
        e = np.delete(e, k)
    if e.size >= 3:
        d = np.diff(e)
        ref = _running_median(d, exclude_self=True)
        out = [e[:1]]
        for i in range(d.size):
            n = int(round(d[i] / ref[i])) if ref[i] > 0 else 1
            if n >= 2 and d[i] > (1 + tol) * ref[i]:
                ins = e[i] + d[i] * np.arange(1, n) / n
                out.append(ins)
                inserted.extend(ins)
            out.append(e[i + 1:i + 2])
        e = np.concatenate(out)
    return e, np.asarray(dropped), np.asarray(inserted)


def smooth_edges(edges: np.ndarray, turns: int = 25, polyorder: int = 2) -> np.ndarray:
    """Savitzky-Golay smoothing of edge time vs turn number (local polynomial of ``polyorder``
    over ``turns`` consecutive edges). The shaft cannot change speed within a few turns, but a
    sampled pulse puts its edge anywhere within one sample (+-0.5 sample of jitter, 0.15 rad at
    25 Hz and fs 512 Hz): left in, that jitter leaves part of a large 1X component unexplained and
    biases the ARX poles. Fewer edges than the window, or turns < 3: unchanged."""
    from scipy.signal import savgol_filter

    e = np.asarray(edges, float)
    w = min(int(turns), e.size if e.size % 2 else e.size - 1)
    if w < 3 or w <= polyorder:
        return e
    return savgol_filter(e, w, polyorder, mode="interp")


def keyphasor_angle(key: np.ndarray, fs: float, *, level: float | None = None, tol: float = 0.25,
                    smooth_turns: int = 25) -> Keyphasor:
    """Shaft angle and speed per sample from a once-per-turn pulse train.

    key: (N,) pulse train (any amplitude), fs [Hz], level: threshold (default: mid-range),
    tol: relative period tolerance for the missing/extra pulse checks, smooth_turns: edge-time
    smoothing window in turns (:func:`smooth_edges`; 0 = raw edges).
    Returns :class:`Keyphasor`; never raises for a bad pulse train (flags instead).
    """
    key = np.asarray(key, float)
    N = key.size
    nan = np.full(N, np.nan)
    edges = rising_edges(key, level)
    if edges.size < 2:
        return Keyphasor(angle=nan, speed_rpm=nan.copy(), edges=edges, flags=["no_keyphasor"])
    edges, dropped, inserted = _clean_periods(edges, tol)
    missing, extra = int(inserted.size), int(dropped.size)
    if smooth_turns and smooth_turns >= 3:
        edges = smooth_edges(edges, smooth_turns)
    flags = []
    if missing:
        flags.append("missing_pulse")
    if extra:
        flags.append("extra_pulse")
    turns = 2 * np.pi * np.arange(edges.size)
    t = np.arange(N, dtype=float)
    angle = np.interp(t, edges, turns)
    d0, d1 = edges[1] - edges[0], edges[-1] - edges[-2]
    before, after = t < edges[0], t > edges[-1]
    angle[before] = 2 * np.pi * (t[before] - edges[0]) / d0
    angle[after] = turns[-1] + 2 * np.pi * (t[after] - edges[-1]) / d1
    angle[t < edges[0] - d0] = np.nan
    angle[t > edges[-1] + d1] = np.nan
    period = np.diff(edges) / fs                 # seconds per turn
    mid = (edges[:-1] + edges[1:]) / 2
    rpm = 60.0 / period
    speed = np.interp(t, mid, rpm) if mid.size > 1 else np.full(N, rpm[0])
    speed[np.isnan(angle)] = np.nan
    return Keyphasor(angle=angle, speed_rpm=speed, edges=edges, missing=missing, extra=extra, flags=flags,
                     inserted=inserted, dropped=dropped)


def window_flags(kp: Keyphasor, start: int, stop: int) -> list[str]:
    """Keyphasor quality flags of the samples ``[start, stop)``: "no_keyphasor" when the angle is
    unknown anywhere in it, "missing_pulse"/"extra_pulse" when a turn was inserted/dropped in it."""
    flags = []
    a = kp.angle[start:stop]
    if a.size == 0 or not np.isfinite(a).all():
        flags.append("no_keyphasor")
    if ((kp.inserted >= start - 1) & (kp.inserted < stop)).any():
        flags.append("missing_pulse")
    if ((kp.dropped >= start - 1) & (kp.dropped < stop)).any():
        flags.append("extra_pulse")
    return flags


def window_speed_rpm(angle: np.ndarray, fs: float) -> float:
    """Mean running speed [rpm] of a window from its angle [rad] (nan if fewer than 2 known)."""
    a = np.asarray(angle, float)
    idx = np.flatnonzero(np.isfinite(a))
    if idx.size < 2 or idx[-1] == idx[0]:
        return float("nan")
    return float((a[idx[-1]] - a[idx[0]]) / ((idx[-1] - idx[0]) / fs) / (2 * np.pi) * 60.0)
