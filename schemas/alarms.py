"""Alarm rules, alarm states and alarm events (ISA-18.2 / IEC 62682 vocabulary).

Alarm events are published as JSON on ``pw/<site>/<machine>/alarms`` and streamed over SSE; their
``id`` grows monotonically and is the SSE id / Last-Event-ID cursor.

Every rule turns one pole observation into one scalar ``value`` and compares it with the alert and
danger setpoints, in the rule's ``direction``:

    kind            value                                          direction
    region/ellipse  normalised radius r (1 on the boundary)         leave: high, enter: low
    region/polygon  1 outside the polygon, 0 inside                 leave: high, enter: low
    distance        Mahalanobis distance d = sqrt(d^2) [sigma]      high; low with approach=True
    rate            |d quantity / dt| [Hz/s or 1/s]                 high
    damping_floor   zeta [-]                                        low
    diagnosis       held-out gain of a run's named cause [-]        high (advisory: one per run, not per window)

so "left the healthy region" is a ``region`` rule with sense ``leave`` and "entered a fault-class
region" one with sense ``enter``; defaults: ellipse/polygon alert at the boundary.

A ``diagnosis`` rule is not evaluated on windows: the diagnoser (``service.jobs``) steps it once per
diagnosed run. A named cause (not ``none`` / ``unexplained``) whose gain exceeds the alert setpoint
(default 0) activates it at level alert (an ISA-18.2 advisory), the cause in ``class_name``; a later
run diagnosed ``none`` clears it; ``unexplained`` holds it.
"""
from __future__ import annotations

from datetime import datetime
from enum import Enum
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator


class AlarmState(str, Enum):
    normal = "normal"
    unack = "unack"  # active, unacknowledged
    ack = "ack"  # active, acknowledged
    rtn_unack = "rtn_unack"  # returned to normal, unacknowledged
    latched = "latched"  # latching alarm cleared, waits for an operator reset (ack)
    shelved = "shelved"  # timed shelving by an operator
    suppressed = "suppressed"  # suppressed by design (transient)
    out_of_service = "out_of_service"


ACTIVE_STATES = frozenset({AlarmState.unack, AlarmState.ack, AlarmState.rtn_unack, AlarmState.latched})
"""States an operator sees on the alarm list (those needing attention)."""


class AlarmLevel(str, Enum):
    alert = "alert"
    danger = "danger"


# The one map between the engine's level numbers and the stored/annunciated names.
_LEVEL_NAMES: tuple[str | None, ...] = (None, AlarmLevel.alert.value, AlarmLevel.danger.value)
_LEVEL_NUMBERS = {name: i for i, name in enumerate(_LEVEL_NAMES)}


def level_name(number: int) -> str | None:
    """Level number (0 none, 1 alert, 2 danger) -> its name (None for 0)."""
    return _LEVEL_NAMES[number]


def level_number(name: str | None) -> int:
    """Level name (None, "alert", "danger") -> its number; 0 for anything else."""
    return _LEVEL_NUMBERS.get(name, 0)


class RuleKind(str, Enum):
    region = "region"
    distance = "distance"
    rate = "rate"
    damping_floor = "damping_floor"
    diagnosis = "diagnosis"


class Ellipse(BaseModel):
    """Ellipse in the rule's plane: centre, semi-axes, rotation of the first axis [rad]."""

    model_config = ConfigDict(extra="forbid")
    shape: Literal["ellipse"] = "ellipse"
    center: tuple[float, float]
    axes: tuple[float, float] = Field(description="semi-axes, > 0, in plane units (Hz and -, or z units)")
    angle_rad: float = 0.0

    @model_validator(mode="after")
    def _check(self) -> Ellipse:
        if not (self.axes[0] > 0 and self.axes[1] > 0):
            raise ValueError(f"ellipse semi-axes must be > 0, got {self.axes}")
        return self


class Polygon(BaseModel):
    """Simple polygon in the rule's plane, vertices in order (closing edge implied)."""

    model_config = ConfigDict(extra="forbid")
    shape: Literal["polygon"] = "polygon"
    vertices: list[tuple[float, float]] = Field(min_length=3)


class RuleSpec(BaseModel):
    """What a rule looks at and when it fires. Fields not used by ``kind`` must stay at defaults."""

    model_config = ConfigDict(extra="forbid")

    kind: RuleKind
    mode: int | None = Field(None, description="tracked mode id; None: every pole (see f_band, pick), the worst counts")
    point: str | None = Field(None, description="only this point; None: every point of the machine")
    channel: str | None = Field(None, description="only this channel ('x', 'y', 'xy'); None: every channel")
    rpm_min: float | None = Field(None, ge=0, description="speed band, lower edge [rpm]")
    rpm_max: float | None = Field(None, ge=0, description="speed band, upper edge [rpm]")
    alert: float | None = Field(None, description="alert setpoint in value units; default per kind")
    danger: float | None = Field(None, description="danger setpoint in value units; None: no danger level")
    hysteresis: float = Field(0.0, ge=0, description="deadband in value units: clears at setpoint -/+ this "
                              "(a polygon's value is 0/1: use the delays there)")
    on_delay_s: float = Field(0.0, ge=0, description="condition must hold this long before it annunciates")
    off_delay_s: float = Field(0.0, ge=0, description="condition must be absent this long before it clears")
    latching: bool = False
    inhibit_not_ok: bool = Field(True, description="windows with quality flags are not evaluated")
    suppress_in_transient: bool = Field(False, description="suppressed by design during startup/coastdown")
    transient_multiplier: float = Field(1.0, gt=0, description="setpoint multiplier in transients (high rules x m, low / m)")
    # which poles stand for the mode when ``mode`` is None: a tracker's ids start again after a gap in
    # the window sequence, so "mode 0" can be any pole; a frequency band says which mode is meant
    f_band: tuple[float, float] | None = Field(None, description="with mode None: only poles with f_hz in "
                                               "[lo, hi] [Hz] count")
    include_harmonics: bool = Field(True, description="poles flagged as k x running speed count (forced "
                                    "responses, not modes)")
    pick: Literal["worst", "nearest"] = Field("worst", description="with mode None: the worst pole counts, or "
                                              "(region rules) the one nearest the region (smallest value): "
                                              "'left the region' then means no pole of the band is in it")
    zeta_sigma: float = Field(0.0, ge=0, description="damping_floor: the value is zeta + k zeta_sd, the "
                              "estimate's upper bound at k sigma, so one uncertain estimate does not cross the floor")
    # region
    plane: Literal["fz", "z"] = Field("fz", description="(f [Hz], zeta) or (Re z, Im z)")
    region: Ellipse | Polygon | None = Field(None, discriminator="shape")
    sense: Literal["leave", "enter"] = "leave"
    # distance
    class_name: str | None = Field(None, description="reference class the distance is measured from")
    candidates: list[str] = Field(default_factory=list, description="classes for nearest-class isolation")
    approach: bool = Field(False, description="alarm when closer than the setpoints (fault class)")
    # rate
    quantity: Literal["f_hz", "zeta"] = "f_hz"

    @model_validator(mode="after")
    def _check(self) -> RuleSpec:
        if self.rpm_min is not None and self.rpm_max is not None and self.rpm_min > self.rpm_max:
            raise ValueError(f"rpm_min {self.rpm_min} > rpm_max {self.rpm_max}")
        if self.f_band is not None and not 0 <= self.f_band[0] < self.f_band[1]:
            raise ValueError(f"f_band must be 0 <= lo < hi [Hz], got {self.f_band}")
        if self.mode is not None and (self.f_band is not None or self.pick != "worst"):
            raise ValueError("f_band and pick select poles when mode is None; a rule on one mode id takes that pole")
        if self.pick == "nearest" and self.kind is not RuleKind.region:
            raise ValueError("pick 'nearest' needs a region rule (nearest to its region)")
        if self.zeta_sigma and self.kind is not RuleKind.damping_floor:
            raise ValueError("zeta_sigma is for damping_floor rules")
        if self.kind is RuleKind.region and self.region is None:
            raise ValueError("a region rule needs a region (ellipse or polygon)")
        if self.kind is RuleKind.distance and not self.class_name:
            raise ValueError("a distance rule needs class_name")
        if self.kind in (RuleKind.rate, RuleKind.damping_floor) and self.alert is None:
            raise ValueError(f"a {self.kind.value} rule needs an alert setpoint")
        if self.kind is RuleKind.distance and self.alert is None:
            raise ValueError("a distance rule needs an alert setpoint [sigma]")
        if self.alert is not None and self.danger is not None:
            if self.direction == "high" and self.danger < self.alert:
                raise ValueError(f"danger {self.danger} below alert {self.alert} for a high-value rule")
            if self.direction == "low" and self.danger > self.alert:
                raise ValueError(f"danger {self.danger} above alert {self.alert} for a low-value rule")
        return self

    @property
    def direction(self) -> Literal["high", "low"]:
        if self.kind is RuleKind.damping_floor:
            return "low"
        if self.kind is RuleKind.region:
            return "high" if self.sense == "leave" else "low"
        if self.kind is RuleKind.distance:
            return "low" if self.approach else "high"
        return "high"

    @property
    def alert_setpoint(self) -> float:
        if self.alert is not None:
            return self.alert
        if self.kind is RuleKind.diagnosis:
            return 0.0  # any named cause (its gain passed the diagnosis' own significance test)
        # Only region rules may omit it: the boundary itself.
        return 1.0 if isinstance(self.region, Ellipse) else 0.5


class AlarmRuleIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    name: str = Field(min_length=1, max_length=128)
    machine_id: int | None = Field(None, description="None: the rule applies to every machine")
    enabled: bool = True
    spec: RuleSpec


class AlarmRuleOut(AlarmRuleIn):
    id: int
    created_at: datetime
    updated_at: datetime


class AlarmOut(BaseModel):
    """Current state of one rule on one source (point/channel)."""

    id: int
    rule_id: int
    rule_name: str
    kind: RuleKind
    machine_id: int
    site: str
    machine: str
    point: str
    channel: str
    state: AlarmState
    level: AlarmLevel | None
    condition_active: bool = Field(description="the debounced condition is true now")
    value: float | None
    class_name: str | None = Field(None, description="nearest reference class at the last evaluation")
    shelved_until: datetime | None
    active_since: datetime | None
    acked_by: str | None
    acked_at: datetime | None
    updated_at: datetime


class AlarmEventOut(BaseModel):
    """One alarm transition (the audit trail row), as published and streamed."""

    id: int = Field(description="monotonically increasing event id: SSE id / Last-Event-ID cursor")
    alarm_id: int
    rule_id: int
    rule_name: str
    kind: RuleKind
    machine_id: int
    site: str
    machine: str
    point: str
    channel: str
    t: datetime = Field(description="UTC time of the transition")
    event: str = Field(description="activate, escalate, deescalate, clear, ack, shelve, unshelve, "
                       "suppress, unsuppress, remove, restore; reclassify (a diagnosis alarm whose "
                       "named cause changed at the same level)")
    from_state: AlarmState
    to_state: AlarmState
    level: AlarmLevel | None
    value: float | None
    class_name: str | None = None
    user: str | None = None
    comment: str | None = None
    message: str = ""


class AckRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    comment: str | None = Field(None, max_length=2000)


class ShelveRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    duration_s: float = Field(gt=0, le=7 * 24 * 3600, description="timed shelving, at most 7 days")
    comment: str | None = Field(None, max_length=2000)


class ServiceRequest(BaseModel):
    """Take an alarm out of service or return it (engineer role)."""

    model_config = ConfigDict(extra="forbid")
    in_service: bool
    comment: str | None = Field(None, max_length=2000)
