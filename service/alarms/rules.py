"""Rule evaluation as pure functions: observation -> value -> level, and on/off-delay debouncing.

Levels are integers: 0 normal, 1 alert, 2 danger. See :mod:`schemas.alarms` for the value each rule
kind computes and its direction.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

from schemas.alarms import Ellipse, Polygon, RuleKind, RuleSpec
from schemas.classes import ReferenceClass
from schemas.poles import Pole, PoleFrame
from schemas.wire import TRANSIENT_STATES, TransientState, quality_ok
from service.alarms.classes import mahalanobis2, nearest_class, observation
from service.alarms.openset import open_set_name


@dataclass(frozen=True)
class Observation:
    """What one rule sees of one frame: time [s since epoch], speed [rpm], state, quality, poles by mode."""

    t_s: float
    point: str
    channel: str
    speed_rpm: float
    state: TransientState
    ok: bool
    poles: Mapping[int, Pole]

    @classmethod
    def from_frame(cls, frame: PoleFrame) -> Observation:
        poles: dict[int, Pole] = {}
        for p in frame.poles:
            poles.setdefault(p.mode, p)
        ok = quality_ok(frame.quality)
        return cls(t_s=frame.t0_ns / 1e9, point=frame.point, channel=frame.channel, speed_rpm=frame.speed_rpm,
                   state=frame.state, ok=ok, poles=poles)

    @property
    def in_transient(self) -> bool:
        return self.state in TRANSIENT_STATES


@dataclass(frozen=True)
class Measurement:
    value: float
    mode: int
    class_name: str | None = None


# ---------------------------------------------------------------------------------------------
# geometry


def ellipse_radius(x: float, y: float, e: Ellipse) -> float:
    """Normalised radius r of (x, y): r = sqrt((u/a)^2 + (v/b)^2) in the ellipse's own axes
    (u, v = (x, y) - centre rotated by -angle); r = 1 on the boundary, < 1 inside."""
    dx, dy = x - e.center[0], y - e.center[1]
    c, s = math.cos(e.angle_rad), math.sin(e.angle_rad)
    u, v = c * dx + s * dy, -s * dx + c * dy
    return math.hypot(u / e.axes[0], v / e.axes[1])


def inside_polygon(x: float, y: float, vertices: Sequence[tuple[float, float]]) -> bool:
    """Even-odd (ray casting) point-in-polygon test."""
    inside = False
    n = len(vertices)
    for i in range(n):
        x1, y1 = vertices[i]
        x2, y2 = vertices[(i + 1) % n]
        if (y1 > y) != (y2 > y):
            x_cross = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
            if x < x_cross:
                inside = not inside
    return inside


def region_value(spec: RuleSpec, pole: Pole) -> float:
    """Value of a region rule for one pole: ellipse radius, or polygon 1 (outside) / 0 (inside)."""
    x, y = (pole.f_hz, pole.zeta) if spec.plane == "fz" else (pole.re, pole.im)
    if isinstance(spec.region, Ellipse):
        return ellipse_radius(x, y, spec.region)
    if isinstance(spec.region, Polygon):
        return 0.0 if inside_polygon(x, y, spec.region.vertices) else 1.0
    raise ValueError(f"region rule without a region: {spec.region!r}")


# ---------------------------------------------------------------------------------------------
# measurement


def measure(
    spec: RuleSpec, obs: Observation, memory: Mapping, classes: Mapping[str, ReferenceClass],
) -> tuple[Measurement | None, dict]:
    """(measurement or None when the frame has no pole the rule looks at, new rule memory).

    With ``spec.mode`` None every pole of ``spec.f_band`` (all when None) is measured and the worst
    one (largest value for a high rule, smallest for a low rule) counts, or with ``pick="nearest"``
    the one nearest the region (smallest value). Harmonic-flagged poles count only with
    ``include_harmonics``. Memory (JSON-able) carries the previous values a rate rule needs:
    {"rate": {mode: [t_s, x]}}.
    """
    modes = [spec.mode] if spec.mode is not None else sorted(obs.poles)
    memory = {k: dict(v) if isinstance(v, dict) else v for k, v in memory.items()}
    found: list[Measurement] = []
    for mode in modes:
        pole = obs.poles.get(mode)
        if pole is None or not candidate(spec, pole):
            continue
        m = _measure_one(spec, obs, mode, pole, memory, classes)
        if m is not None:
            found.append(m)
    if not found:
        return None, memory
    if spec.pick == "nearest" or spec.direction == "low":
        return min(found, key=lambda m: m.value), memory
    return max(found, key=lambda m: m.value), memory


def candidate(spec: RuleSpec, pole: Pole) -> bool:
    """Whether ``pole`` is one the rule looks at: in its frequency band, and not a harmonic of the
    running speed unless the rule includes those."""
    if pole.harmonic and not spec.include_harmonics:
        return False
    band = spec.f_band
    return band is None or band[0] <= pole.f_hz <= band[1]


def _measure_one(spec, obs, mode, pole, memory, classes) -> Measurement | None:
    if spec.kind is RuleKind.damping_floor:
        return Measurement(pole.zeta + spec.zeta_sigma * pole.zeta_sd, mode)
    if spec.kind is RuleKind.region:
        return Measurement(region_value(spec, pole), mode)
    if spec.kind is RuleKind.rate:
        rate_mem = memory.setdefault("rate", {})
        x = getattr(pole, spec.quantity)
        prev = rate_mem.get(str(mode))
        rate_mem[str(mode)] = [obs.t_s, x]
        if prev is None or obs.t_s <= prev[0]:
            return None
        return Measurement(abs(x - prev[1]) / (obs.t_s - prev[0]), mode)
    if spec.kind is RuleKind.distance:
        cls = classes.get(spec.class_name)
        if cls is None:
            raise LookupError(f"reference class {spec.class_name!r} not found")
        o = observation(cls.features, obs.poles, mode)
        if o is None:
            return None
        x, cov = o
        d = math.sqrt(max(0.0, mahalanobis2(x, cov, cls)))
        name = None
        cands = [classes[c] for c in spec.candidates if c in classes and classes[c].features == cls.features]
        if cands:  # nearest class, or "unknown" beyond its calibrated limit (the recogniser's rule)
            name = open_set_name(nearest_class(x, cov, cands).d2_all, {c.name: c.source for c in cands})
        return Measurement(d, mode, name)
    raise ValueError(f"unknown rule kind {spec.kind!r}")


# ---------------------------------------------------------------------------------------------
# levels


def classify(spec: RuleSpec, value: float, current: int, *, in_transient: bool = False) -> int:
    """Instant level (0, 1 alert, 2 danger) of ``value`` given the current debounced level.

    High rule: a level becomes true when value > setpoint and stays true while
    value > setpoint - hysteresis (low rules mirrored). During a transient the setpoints are
    multiplied by ``transient_multiplier`` (high rules) or divided by it (low rules).
    """
    high = spec.direction == "high"
    mult = spec.transient_multiplier if in_transient else 1.0
    scale = mult if high else 1.0 / mult

    def beyond(sp: float, active: bool) -> bool:
        sp = sp * scale
        if active:
            sp = sp - spec.hysteresis if high else sp + spec.hysteresis
        return value > sp if high else value < sp

    if not math.isfinite(value):
        return current  # a NaN pole says nothing; hold
    if spec.danger is not None and beyond(spec.danger, current >= 2):
        return 2
    if beyond(spec.alert_setpoint, current >= 1):
        return 1
    return 0


@dataclass(frozen=True)
class Condition:
    """Debounced condition: ``level`` is what the alarm sees; a change waits in ``pending``."""

    level: int = 0
    pending: int | None = None
    pending_since: float | None = None  # [s]

    def to_json(self) -> dict:
        return {"level": self.level, "pending": self.pending, "pending_since": self.pending_since}

    @classmethod
    def from_json(cls, d: Mapping | None) -> Condition:
        d = d or {}
        return cls(level=int(d.get("level", 0)), pending=d.get("pending"), pending_since=d.get("pending_since"))


def debounce(cond: Condition, raw: int, t_s: float, on_delay_s: float, off_delay_s: float) -> Condition:
    """Apply on/off delays: a rise in level must persist ``on_delay_s``, a fall ``off_delay_s``
    (measured on data time ``t_s``) before ``level`` follows ``raw``. A new target restarts the wait."""
    if raw == cond.level:
        return replace(cond, pending=None, pending_since=None)
    if cond.pending != raw:
        cond = replace(cond, pending=raw, pending_since=t_s)
    delay = on_delay_s if raw > cond.level else off_delay_s
    if t_s - cond.pending_since >= delay:
        return Condition(level=raw)
    return cond


def in_speed_band(spec: RuleSpec, speed_rpm: float) -> bool:
    return (spec.rpm_min is None or speed_rpm >= spec.rpm_min) and (spec.rpm_max is None or speed_rpm <= spec.rpm_max)


def applies_to(spec: RuleSpec, obs: Observation) -> bool:
    if spec.kind is RuleKind.diagnosis:  # stepped per diagnosed run (service.alarms.diagnosis), never per window
        return False
    return (spec.point is None or spec.point == obs.point) and (spec.channel is None or spec.channel == obs.channel)


@dataclass(frozen=True)
class StepResult:
    condition: Condition
    memory: dict = field(default_factory=dict)
    measurement: Measurement | None = None
    evaluated: bool = False


def step(spec: RuleSpec, obs: Observation, cond: Condition, memory: Mapping,
         classes: Mapping[str, ReferenceClass]) -> StepResult:
    """One observation through one rule: inhibition, speed band, measurement, level, debounce.

    Not-OK windows (with ``inhibit_not_ok``) are not evaluated: the condition holds. Outside the
    speed band the rule does not apply and the condition falls to 0 (through the off-delay).
    """
    if spec.inhibit_not_ok and not obs.ok:
        return StepResult(cond, dict(memory))
    if not in_speed_band(spec, obs.speed_rpm):
        return StepResult(debounce(cond, 0, obs.t_s, spec.on_delay_s, spec.off_delay_s), dict(memory), None, True)
    meas, memory = measure(spec, obs, memory, classes)
    if meas is None:
        return StepResult(cond, memory)
    raw = classify(spec, meas.value, cond.level, in_transient=obs.in_transient)
    return StepResult(debounce(cond, raw, obs.t_s, spec.on_delay_s, spec.off_delay_s), memory, meas, True)

