"""Keyphasor processing: once-per-turn pulses -> shaft speed and shaft angle per sample.

A pulse is a rising crossing of ``high`` after the signal has been at or below ``low`` (hysteresis,
so noise on a slow edge gives one pulse, not many). Its time is interpolated linearly between the
two samples that straddle ``high``. Between accepted pulses at sample positions p_k < p_{k+1}:

    angle(i) = 2 pi (i - p_k) / (p_{k+1} - p_k)  mod 2 pi          [rad], 0 at the pulse
    speed(i) = 60 fs / (p_{k+1} - p_k)                                [rpm]

so a sample gets its angle when the *next* pulse arrives: the output lags the input by up to one
revolution, never more than ``60 fs / min_rpm`` samples (then the samples are finalised as
``no_keyphasor`` with speed 0: the shaft turns slower than ``min_rpm`` or the keyphasor is lost).

Each new period is checked against the one predicted from the last two (constant acceleration):
``r = period / predicted``. ``r < 1 - tol``: an extra pulse (noise, a scratch on the shaft) -> it is
ignored and the revolution is flagged ``extra_pulse``. ``r`` near an integer m >= 2: m - 1 missing
pulses -> m equal revolutions are interpolated and flagged ``missing_pulse``. Any other
``r > 1 + tol`` is kept and flagged ``missing_pulse`` too (irregular).

``polarity=-1`` handles the negative-going notch of a proximity-probe keyphasor.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

NO_KEYPHASOR = 1
MISSING_PULSE = 2
EXTRA_PULSE = 4
TWO_PI = 2.0 * np.pi


@dataclass(frozen=True)
class KeyOutput:
    """Finalised samples, in order, continuing where the previous output stopped."""

    angle: np.ndarray  # [rad] in [0, 2 pi)
    speed_rpm: np.ndarray  # [rpm]
    flags: np.ndarray  # uint8 bit mask of NO_KEYPHASOR | MISSING_PULSE | EXTRA_PULSE

    def __len__(self) -> int:
        return len(self.angle)


def _concat(parts: list[KeyOutput]) -> KeyOutput:
    if not parts:
        return KeyOutput(np.zeros(0), np.zeros(0), np.zeros(0, np.uint8))
    return KeyOutput(
        np.concatenate([p.angle for p in parts]),
        np.concatenate([p.speed_rpm for p in parts]),
        np.concatenate([p.flags for p in parts]).astype(np.uint8),
    )


class Keyphasor:
    """Streaming keyphasor: :meth:`feed` raw key samples, get finalised angle/speed/flags back.

    ``high``/``low`` are thresholds in the signal's unit after multiplying by ``polarity``; if both
    are None they are set from the first data with any range (40 % / 60 % of min..max) -- fine for
    a clean 0/1 or TTL train, give them explicitly for a real probe.
    """

    def __init__(self, fs: float, high: float | None = None, low: float | None = None, *, polarity: int = 1,
                 min_rpm: float = 30.0, tol: float = 0.3):
        if not (np.isfinite(fs) and fs > 0):
            raise ValueError(f"sampling frequency must be a positive number of Hz, not {fs!r}")
        if (high is None) != (low is None):
            raise ValueError("give both keyphasor thresholds high and low, or neither (automatic)")
        if high is not None and not low < high:
            raise ValueError(f"keyphasor threshold low ({low}) must be below high ({high}) for hysteresis")
        if polarity not in (1, -1):
            raise ValueError(f"keyphasor polarity must be +1 or -1, not {polarity}")
        if not min_rpm > 0:
            raise ValueError(f"min_rpm must be positive, not {min_rpm}")
        if not 0 < tol < 0.5:
            raise ValueError(f"tol must be in (0, 0.5), not {tol}")
        self.fs = float(fs)
        self.high, self.low = high, low
        self.polarity = polarity
        self.min_rpm = float(min_rpm)
        self.tol = float(tol)
        self.max_gap = 60.0 * self.fs / self.min_rpm  # [samples] longest revolution accepted
        self._n = 0  # global index of the next input sample
        self._done = 0  # global index of the first sample not yet finalised
        self._prev_value: float | None = None
        self._armed = True
        self._anchor: float | None = None  # last accepted pulse [fractional sample index]
        self._period: float | None = None  # last period [samples]
        self._prev_period: float | None = None
        self._span_flags = 0
        self._rejected = 0
        self._lo_seen, self._hi_seen = math.inf, -math.inf
        self.pulses = 0  # accepted pulses (not the ignored extra ones, not the interpolated missing ones)
        self.extra = 0
        self.missing = 0
        self._segs: list[tuple[int, float, float, int]] = []
        self._out_done = 0  # global index where the next output starts

    # -- output segments -------------------------------------------------------------------------
    # Finalised stretches are recorded as (end, start, period, flags) and turned into arrays once
    # per feed: a numpy call per revolution would cost more than the rest of the edge pipeline.
    def _emit_flat(self, end: int, flags: int) -> None:
        """Finalise [done, end) with speed 0, angle unknown (NaN) and ``flags``."""
        end = min(int(end), self._n)
        if end > self._done:
            self._segs.append((end, 0.0, 0.0, flags))
            self._done = end

    def _emit_rev(self, start: float, period: float, end: int, flags: int) -> None:
        """Finalise [done, end) as part of a revolution that began at ``start`` and lasts ``period``."""
        end = min(int(end), self._n)
        if end > self._done:
            self._segs.append((end, start, period, flags))
            self._done = end

    def _collect(self) -> KeyOutput:
        segs, self._segs = self._segs, []
        begin = self._out_done
        if not segs:
            return KeyOutput(np.zeros(0), np.zeros(0), np.zeros(0, np.uint8))
        ends, starts, periods, flags = (np.array(c) for c in zip(*segs))
        lengths = np.diff(np.concatenate(([begin], ends))).astype(np.int64)
        self._out_done = int(ends[-1])
        i = np.arange(begin, self._out_done, dtype=np.float64)
        start = np.repeat(starts, lengths)
        period = np.repeat(periods, lengths)
        rev = period > 0
        safe = np.where(rev, period, 1.0)
        # unknown angle is NaN, not 0: the identifier leaves NaN rows out of the harmonic fit,
        # while a 0 would be taken for a real shaft angle
        angle = np.where(rev, np.mod(TWO_PI * (i - start) / safe, TWO_PI), np.nan)
        speed = np.where(rev, 60.0 * self.fs / safe, 0.0)
        return KeyOutput(angle, speed, np.repeat(flags.astype(np.uint8), lengths))

    # -- pulses ----------------------------------------------------------------------------------
    def _accept(self, p: float) -> None:
        anchor = self._anchor
        self.pulses += 1
        if anchor is None:
            self._anchor, self._period = p, None
            return
        per = p - anchor
        if per > self.max_gap:  # slower than min_rpm: no usable reference over this stretch
            self._emit_flat(math.ceil(p), NO_KEYPHASOR)
            self._anchor, self._period, self._prev_period, self._span_flags = p, None, None, 0
            return
        if self._period is None:
            # first period after a start or a break: the samples just before the first pulse get
            # their angle by extrapolating this period backwards, older ones cannot
            self._emit_flat(math.ceil(anchor - per), NO_KEYPHASOR)
            self._emit_rev(anchor, per, math.ceil(anchor), 0)
            self._emit_rev(anchor, per, math.ceil(p), self._span_flags)
            self._prev_period, self._period, self._anchor, self._span_flags = None, per, p, 0
            return
        if self._prev_period is None:
            # one period known: no acceleration estimate yet (a start from rest shortens the
            # first revolutions by half each), so the second period is taken as it comes
            r = 1.0
        else:
            s1, s2 = 1.0 / self._prev_period, 1.0 / self._period
            r = per * max(2.0 * s2 - s1, 0.5 * s2)
        # a pulse time is known to about one sample (a rectangular pulse gives no sub-sample
        # crossing), and r extrapolates two such periods: at a few samples per turn (fs 512 Hz,
        # 5000-7000 rpm: 4-6) that alone moves r by +-0.3-0.5. Widen the tolerance by two samples
        # of the period, or every revolution there is flagged and the speed estimate collapses.
        tol = self.tol + 2.0 / max(per, 1.0)
        if r < 1.0 - tol:
            self.pulses -= 1
            self.extra += 1
            self._span_flags |= EXTRA_PULSE
            self._rejected += 1
            if self._rejected >= 3:  # the rhythm itself changed: resynchronise on this pulse
                self.pulses += 1
                self._emit_rev(anchor, per, math.ceil(p), self._span_flags)
                self._anchor, self._period, self._prev_period, self._span_flags = p, None, None, 0
                self._rejected = 0
            return
        self._rejected = 0
        m = 1
        flags = self._span_flags
        if r > 1.0 + tol:
            flags |= MISSING_PULSE
            m = max(1, int(round(r)))
            if abs(r - m) >= tol:
                m = 1
            self.missing += max(m - 1, 1)
        sub = per / m
        for k in range(m):
            start = anchor + k * sub
            self._emit_rev(start, sub, math.ceil(start + sub), flags)
        self._prev_period, self._period, self._anchor, self._span_flags = self._period, sub, p, 0

    def _auto_thresholds(self, v: np.ndarray) -> None:
        finite = v[np.isfinite(v)]
        if len(finite):
            self._lo_seen = min(self._lo_seen, float(finite.min()))
            self._hi_seen = max(self._hi_seen, float(finite.max()))
        rng = self._hi_seen - self._lo_seen
        if rng > 0 and np.isfinite(rng):
            self.low = self._lo_seen + 0.4 * rng
            self.high = self._lo_seen + 0.6 * rng

    def _edges(self, v: np.ndarray) -> list[float]:
        """Fractional global positions of rising crossings in ``v`` (hysteresis state kept)."""
        if self.high is None:
            self._auto_thresholds(v)
            if self.high is None:
                return []
        state = np.zeros(len(v), np.int8)
        state[v >= self.high] = 1
        state[v <= self.low] = -1  # NaN is neither: it holds the state
        idx = np.flatnonzero(state)
        if len(idx) == 0:
            return []
        vals = state[idx]
        prev = np.concatenate(([-1 if self._armed else 1], vals[:-1]))
        rising = idx[(vals == 1) & (prev == -1)]
        self._armed = bool(vals[-1] == -1)
        if len(rising) == 0:
            return []
        before = np.where(rising > 0, v[np.maximum(rising - 1, 0)], np.nan if self._prev_value is None else self._prev_value)
        now = v[rising]
        with np.errstate(invalid="ignore", divide="ignore"):
            frac = (self.high - before) / (now - before)
        frac = np.where(np.isfinite(frac), np.clip(frac, 0.0, 1.0), 1.0)
        return (self._n + rising - 1 + frac).tolist()

    # -- public ----------------------------------------------------------------------------------
    def feed(self, key: np.ndarray) -> KeyOutput:
        """Process the next raw key samples; return the samples finalised by them (maybe none)."""
        v = self.polarity * np.asarray(key, dtype=np.float64)
        pulses = self._edges(v)
        self._prev_value = float(v[-1]) if len(v) else self._prev_value
        self._n += len(v)
        for p in pulses:
            self._accept(p)
        limit = self._n - self.max_gap
        if self._anchor is None:
            self._emit_flat(math.floor(limit), NO_KEYPHASOR)
        elif self._anchor < limit:  # no pulse for longer than one slowest revolution
            self._emit_flat(math.floor(limit), NO_KEYPHASOR)
            self._anchor, self._period, self._prev_period, self._span_flags = None, None, None, 0
        elif self._period is None:
            self._emit_flat(math.floor(self._anchor - self.max_gap), NO_KEYPHASOR)
        return self._collect()

    def flush(self) -> KeyOutput:
        """End of stream: finalise what is pending, extrapolating the last revolution if there is one."""
        if self._anchor is not None and self._period is not None and self._n - self._anchor <= self.max_gap:
            self._emit_rev(self._anchor, self._period, self._n, self._span_flags)
        self._emit_flat(self._n, NO_KEYPHASOR)
        return self._collect()

    @property
    def pending(self) -> int:
        """Samples fed but not finalised yet."""
        return self._n - self._done


def process(key: np.ndarray, fs: float, **kw) -> KeyOutput:
    """Whole-array convenience: feed everything, flush, return angle/speed/flags for every sample."""
    kp = Keyphasor(fs, **kw)
    return _concat([kp.feed(key), kp.flush()])
