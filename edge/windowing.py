"""Windowing and window quality.

:class:`Windower` cuts aligned sample streams into windows of ``size`` samples every ``hop`` samples
(hop < size overlaps, hop > size skips). :func:`assess` returns the not-OK flags of one window:

    nan               any non-finite sample in x, y
    flatline          x or y peak-to-peak <= flat_ptp [m], or a run of >= flat_run_frac * n
                      identical consecutive samples that is not at the window's extreme
    clipping          >= clip_run consecutive samples at the window's max or min while the rest
                      varies (an ADC or probe range limit), or any |v| >= clip_level when given [m]
    no_keyphasor      some sample had no keyphasor reference (speed 0, angle meaningless)
    missing_pulse     a revolution was interpolated over missing pulses
    extra_pulse       an extra pulse was ignored
    gap_out_of_range  the window mean (the probe gap, DC) of x or y outside gap_range [m]
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from edge.keyphasor import EXTRA_PULSE, MISSING_PULSE, NO_KEYPHASOR
from schemas.wire import Quality


@dataclass(frozen=True)
class QualityConfig:
    flat_ptp: float = 1e-12  # [m]
    flat_run_frac: float = 0.1
    clip_run: int = 3
    clip_level: float | None = None  # [m], absolute value
    gap_range: tuple[float, float] | None = None  # [m], window mean of x and y

    def __post_init__(self) -> None:
        if self.gap_range is not None and not self.gap_range[0] < self.gap_range[1]:
            raise ValueError(f"gap range {self.gap_range} must be (low, high) with low < high")
        if self.clip_run < 2:
            raise ValueError(f"clip_run must be >= 2, not {self.clip_run}")


def _runs(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(start index, length) of runs of identical consecutive values."""
    if len(v) == 0:
        return np.zeros(0, int), np.zeros(0, int)
    change = np.flatnonzero(np.diff(v) != 0) + 1
    starts = np.concatenate(([0], change))
    lengths = np.diff(np.concatenate((starts, [len(v)])))
    return starts, lengths


def _signal_flags(v: np.ndarray, c: QualityConfig) -> set[Quality]:
    flags: set[Quality] = set()
    if not np.all(np.isfinite(v)):
        flags.add(Quality.nan)
        v = v[np.isfinite(v)]
        if len(v) == 0:
            return flags
    lo, hi = float(v.min()), float(v.max())
    if hi - lo <= c.flat_ptp:
        flags.add(Quality.flatline)
        return flags
    if c.clip_level is not None and max(abs(lo), abs(hi)) >= c.clip_level:
        flags.add(Quality.clipping)
    if not np.any(v[1:] == v[:-1]):  # no two equal neighbours (any noisy float signal): no runs
        starts = lengths = np.zeros(0, int)
    else:
        starts, lengths = _runs(v)
    vals = v[starts]
    at_edge = (vals == lo) | (vals == hi)
    if np.any(at_edge & (lengths >= c.clip_run)):
        flags.add(Quality.clipping)
    if np.any(~at_edge & (lengths >= max(c.clip_run, int(np.ceil(c.flat_run_frac * len(v)))))):
        flags.add(Quality.flatline)
    if c.gap_range is not None:
        mean = float(v.mean())
        if not c.gap_range[0] <= mean <= c.gap_range[1]:
            flags.add(Quality.gap_out_of_range)
    return flags


_ORDER = list(Quality)


def assess(x: np.ndarray, y: np.ndarray, key_flags: np.ndarray | None = None,
           config: QualityConfig = QualityConfig()) -> list[Quality]:
    """Not-OK flags of one window (see the module docstring), in the order of :class:`Quality`."""
    flags = _signal_flags(np.asarray(x, float), config) | _signal_flags(np.asarray(y, float), config)
    if key_flags is not None and len(key_flags):
        bits = int(np.bitwise_or.reduce(np.asarray(key_flags, np.uint8)))
        if bits & NO_KEYPHASOR:
            flags.add(Quality.no_keyphasor)
        if bits & MISSING_PULSE:
            flags.add(Quality.missing_pulse)
        if bits & EXTRA_PULSE:
            flags.add(Quality.extra_pulse)
    return sorted(flags, key=_ORDER.index)


@dataclass(frozen=True)
class Window:
    start: int  # global index of the first sample
    data: dict[str, np.ndarray]  # name -> samples of this window


class Windower:
    """Aligned named streams in, windows of ``size`` every ``hop`` samples out."""

    def __init__(self, size: int = 512, hop: int | None = None):
        hop = size if hop is None else hop
        if size <= 0 or hop <= 0:
            raise ValueError(f"window size ({size}) and hop ({hop}) must be positive")
        self.size, self.hop = int(size), int(hop)
        self._buf: dict[str, np.ndarray] | None = None
        self._buf_start = 0  # global index of _buf[...][0]
        self._next = 0  # global index where the next window starts

    def feed(self, **streams: np.ndarray) -> list[Window]:
        lengths = {len(v) for v in streams.values()}
        if len(lengths) != 1:
            raise ValueError(f"streams differ in length: { {k: len(v) for k, v in streams.items()} }")
        if self._buf is None:
            self._buf = {k: np.asarray(v) for k, v in streams.items()}
        else:
            if set(streams) != set(self._buf):
                raise ValueError(f"streams {sorted(streams)} differ from the first feed {sorted(self._buf)}")
            self._buf = {k: np.concatenate((self._buf[k], np.asarray(streams[k]))) for k in self._buf}
        out = []
        end = self._buf_start + len(next(iter(self._buf.values())))
        while self._next + self.size <= end:
            a = self._next - self._buf_start
            out.append(Window(self._next, {k: v[a : a + self.size].copy() for k, v in self._buf.items()}))
            self._next += self.hop
        drop = min(self._next, end) - self._buf_start
        if drop > 0:
            self._buf = {k: v[drop:] for k, v in self._buf.items()}
            self._buf_start += drop
        return out
