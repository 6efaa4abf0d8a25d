"""Transient capture: stopped / startup / steady / coastdown from the shaft speed, and which windows to keep.

The state is decided once per window from its mean speed and the acceleration a [rpm/s], the
least-squares slope of speed against time over the last ``slope_span_s`` seconds of windows:

    speed < stop_rpm                           -> stopped   (ends a run)
    a >  accel_rpm_s                           -> startup   (a new run starts when the state changes)
    a < -accel_rpm_s                           -> coastdown (idem)
    |a| < accel_rpm_s / 2 for steady_hold_s    -> steady
    otherwise                                  -> the previous state (hysteresis); from stopped: startup

Which windows are kept (published):
  * ``states``: the states to keep at all (default: every state, nothing is silently dropped);
  * analysis range: in a startup or coastdown keep only windows whose start lies
    ``range_start_s`` .. ``range_end_s`` after the run began (the seed paper drops the first 10 s of
    a startup: ``range_start_s=10``; its Table 1 uses 10-90 s);
  * delta-rpm trigger: in a transient keep a window only when the speed moved by ``delta_rpm``
    since the last kept one (0: every window);
  * delta-time trigger: in steady or stopped keep a window only every ``delta_t_s`` (0: every window).
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from schemas.wire import TransientState


@dataclass(frozen=True)
class CaptureConfig:
    stop_rpm: float = 60.0
    accel_rpm_s: float = 10.0
    slope_span_s: float = 3.0
    steady_hold_s: float = 2.0
    states: frozenset[TransientState] = field(default_factory=lambda: frozenset(TransientState))
    range_start_s: float = 0.0
    range_end_s: float | None = None
    delta_rpm: float = 0.0
    delta_t_s: float = 0.0

    def __post_init__(self) -> None:
        if self.stop_rpm < 0 or self.accel_rpm_s <= 0 or self.slope_span_s <= 0 or self.steady_hold_s < 0:
            raise ValueError("capture: stop_rpm >= 0, accel_rpm_s > 0, slope_span_s > 0, steady_hold_s >= 0")
        if self.range_end_s is not None and self.range_end_s <= self.range_start_s:
            raise ValueError(f"capture: analysis range end {self.range_end_s} s must be after its start {self.range_start_s} s")
        if self.delta_rpm < 0 or self.delta_t_s < 0:
            raise ValueError("capture: delta_rpm and delta_t_s must be >= 0")


@dataclass(frozen=True)
class Decision:
    state: TransientState
    keep: bool
    run_start: float | None  # [s] start of the current startup/coastdown, None outside one
    run_index: int  # increments with every new startup or coastdown
    accel_rpm_s: float


_TRANSIENT = (TransientState.startup, TransientState.coastdown)


class TransientCapture:
    """Feed one (t [s], speed [rpm]) per window to :meth:`update`, in time order."""

    def __init__(self, config: CaptureConfig = CaptureConfig()):
        self.config = config
        self.state = TransientState.stopped
        self.run_start: float | None = None
        self.run_index = 0
        self._hist: deque[tuple[float, float]] = deque()
        self._calm_since: float | None = None
        self._last_kept: tuple[float, float] | None = None  # (t, speed)

    def _slope(self) -> float:
        n = len(self._hist)
        if n < 2:
            return 0.0
        tm = sum(t for t, _ in self._hist) / n
        vm = sum(v for _, v in self._hist) / n
        den = sum((t - tm) ** 2 for t, _ in self._hist)
        return sum((t - tm) * (v - vm) for t, v in self._hist) / den if den > 0 else 0.0

    def _next_state(self, t: float, speed: float, a: float) -> TransientState:
        c = self.config
        if speed < c.stop_rpm:
            return TransientState.stopped
        if abs(a) < 0.5 * c.accel_rpm_s:
            self._calm_since = t if self._calm_since is None else self._calm_since
        else:
            self._calm_since = None
        if a > c.accel_rpm_s:
            return TransientState.startup
        if a < -c.accel_rpm_s:
            return TransientState.coastdown
        if self._calm_since is not None and t - self._calm_since >= c.steady_hold_s:
            return TransientState.steady
        if self.state == TransientState.stopped:
            return TransientState.startup
        return self.state

    def update(self, t: float, speed_rpm: float) -> Decision:
        c = self.config
        self._hist.append((float(t), float(speed_rpm)))
        while self._hist and self._hist[0][0] < t - c.slope_span_s:
            self._hist.popleft()
        a = self._slope()
        new = self._next_state(float(t), float(speed_rpm), a)
        if new != self.state:
            if new in _TRANSIENT:
                self.run_index += 1
                self.run_start = float(t)
            else:
                self.run_start = None
            self._last_kept = None
            self.state = new
        keep = new in c.states
        if keep and new in _TRANSIENT:
            elapsed = t - (self.run_start if self.run_start is not None else t)
            keep = elapsed >= c.range_start_s and (c.range_end_s is None or elapsed <= c.range_end_s)
            if keep and c.delta_rpm > 0 and self._last_kept is not None:
                keep = abs(speed_rpm - self._last_kept[1]) >= c.delta_rpm
        elif keep and c.delta_t_s > 0 and self._last_kept is not None:
            keep = t - self._last_kept[0] >= c.delta_t_s
        if keep:
            self._last_kept = (float(t), float(speed_rpm))
        return Decision(new, keep, self.run_start, self.run_index, a)
