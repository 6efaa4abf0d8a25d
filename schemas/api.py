"""Request and response models of the PoleWatch HTTP API (``/api/v1``).

Units: SI inside (Hz, damping ratio [-]); speed in rpm where a field says ``_rpm``. Times are UTC
ISO-8601 (``2026-12-14T20:51:13.123456Z``); pole rows also carry ``t_ns`` (UTC nanoseconds since the
epoch) because that is the exact key the store and the wire use.
"""
from __future__ import annotations

from datetime import datetime
from enum import Enum
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from schemas.alarms import AlarmEventOut, AlarmOut
from schemas.classes import ReferenceClass


class _Out(BaseModel):
    model_config = ConfigDict(from_attributes=True)


class _In(BaseModel):
    model_config = ConfigDict(extra="forbid")


# -- health ---------------------------------------------------------------------------------
class Health(_Out):
    status: Literal["ok", "degraded"] = Field(description="'degraded' when the database or Zenoh is not available")
    database: Literal["ok", "unavailable"]
    database_error: str | None = None
    zenoh: Literal["ok", "off", "error"]
    zenoh_error: str | None = None
    version: str


# -- machines -------------------------------------------------------------------------------
class PointOut(_Out):
    id: int
    name: str


class MachineOut(_Out):
    id: int
    site: str
    name: str
    type: str | None = Field(None, description="machine type, e.g. 'pump-200kW'")
    points: list[str] = Field(description="measurement point names")
    last_t_ns: int | None = Field(None, description="time of the newest pole stored [UTC ns]")


class MachineList(_Out):
    items: list[MachineOut]


class MachineStatus(str, Enum):
    ok = "ok"
    alert = "alert"
    danger = "danger"
    not_ok = "not_ok"
    no_data = "no_data"


class ModeState(_Out):
    point: str
    channel: str
    mode: int = Field(description="tracked mode id")
    f_hz: float = Field(description="latest natural frequency [Hz]")
    zeta: float = Field(description="latest damping ratio [-]")
    f_sd: float = Field(description="standard deviation of f [Hz]")
    zeta_sd: float = Field(description="standard deviation of zeta [-]")
    harmonic: int = Field(description="k when locked to k x running speed, else 0")
    t: datetime = Field(description="time of the window the pole comes from (UTC)")


class PointState(_Out):
    point: str
    seq: int = Field(description="sequence number of the latest stored window")
    t: datetime = Field(description="end of the latest stored window (UTC)")
    speed_rpm: float = Field(description="mean shaft speed of that window [rpm]")
    state: str = Field(description="transient state: stopped, startup, steady, coastdown, unknown")
    quality: list[str] = Field(description="quality flags of that window; empty = OK")
    ok: bool


class WorstAlarm(_Out):
    alarm_id: int
    rule_id: int
    rule: str
    level: str | None
    state: str
    point: str
    channel: str
    value: float | None
    class_name: str | None
    since: datetime | None


class MachineState(_Out):
    """Everything a SCADA poll needs about one machine in one object."""

    machine_id: int
    site: str
    machine: str
    type: str | None
    status: MachineStatus = Field(
        description="danger/alert: worst active alarm level; not_ok: latest window of a point has "
        "quality flags; no_data: nothing stored yet; ok otherwise"
    )
    worst_alarm: WorstAlarm | None
    active_alarms: int = Field(description="alarms not in the normal state (shelved excluded)")
    unacknowledged_alarms: int
    points: list[PointState]
    modes: list[ModeState] = Field(description="latest f and zeta per (point, channel, mode)")
    quality: list[str] = Field(description="union of the quality flags of the latest window per point")
    last_update: datetime | None = Field(description="latest stored window end or alarm change (UTC)")
    present: bool | None = Field(description="edge agent liveliness; null when the API runs without Zenoh")


class MachineStateList(_Out):
    items: list[MachineState]
    cursor: datetime | None = Field(
        description="latest `last_update` in this answer (or the `since` given): pass it as `since` next time"
    )


# -- poles ----------------------------------------------------------------------------------
class PoleRow(_Out):
    t: datetime = Field(description="window start (UTC)")
    t_ns: int = Field(description="window start, UTC ns since the epoch")
    point: str
    channel: str
    mode: int
    f_hz: float = Field(description="natural frequency [Hz]")
    zeta: float = Field(description="damping ratio [-]")
    f_sd: float = Field(description="standard deviation of f [Hz]")
    zeta_sd: float = Field(description="standard deviation of zeta [-]")
    speed_rpm: float = Field(description="mean shaft speed of the window [rpm]")
    harmonic: int
    ok: bool = Field(description="window had no quality flags")
    n: int = Field(1, description="poles averaged into this row (1 unless downsampled)")


class PoleHistory(_Out):
    machine_id: int
    bucket_s: float | None = Field(description="downsampling bucket [s]; null = raw rows")
    items: list[PoleRow]
    next_cursor: str | None = Field(description="pass as `cursor` for the next page; null = last page")


class FleetPoleRow(PoleRow):
    site: str
    machine: str
    machine_id: int
    machine_type: str | None


class FleetPoleList(_Out):
    items: list[FleetPoleRow]
    next_cursor: str | None


class FleetAggregate(_Out):
    site: str
    machine: str
    machine_id: int
    machine_type: str | None
    mode: int
    n: int = Field(description="pole rows aggregated")
    f_mean_hz: float
    f_min_hz: float
    f_max_hz: float
    zeta_mean: float
    zeta_min: float
    zeta_max: float
    t_first: datetime
    t_last: datetime


class FleetAggregateList(_Out):
    items: list[FleetAggregate]


# -- agents ---------------------------------------------------------------------------------
class AgentOut(_Out):
    site: str
    machine: str
    present: bool
    since: datetime = Field(description="when the agent appeared (present) or disappeared (not present), UTC")
    machine_id: int | None = Field(description="store id of the machine, null when nothing is stored for it yet")


class AgentList(_Out):
    zenoh: Literal["ok", "off", "error"]
    items: list[AgentOut]


# -- alarms (item models live in schemas.alarms, shared with the alarm engine) ---------------
class AlarmList(_Out):
    items: list[AlarmOut]


class AlarmActionResult(_Out):
    alarm: AlarmOut = Field(description="the alarm after the action")
    events: list[AlarmEventOut] = Field(description="transitions the action caused; empty when it changed nothing")


class AlarmEventList(_Out):
    items: list[AlarmEventOut]
    next_cursor: int | None = Field(description="pass as `after_id` to continue; null when nothing more now")


class ClassesPut(_In):
    machine_id: int | None = Field(None, ge=1, le=2_147_483_647, description="null: fleet-wide classes")
    classes: list[ReferenceClass] = Field(min_length=1, max_length=1000)


# -- tokens ---------------------------------------------------------------------------------
class Role(str, Enum):
    viewer = "viewer"
    operator = "operator"
    engineer = "engineer"
    admin = "admin"


class TokenCreate(_In):
    role: Role
    name: str = Field(min_length=1, max_length=128, pattern=r"^[^\x00-\x1f]+$")
    expires_in_s: float | None = Field(None, gt=0, le=10 * 365 * 86400, allow_inf_nan=False,
                                       description="refused this many seconds from now (omitted: until revoked)")


class TokenOut(_Out):
    id: int
    name: str
    role: Role
    created_at: datetime
    revoked_at: datetime | None
    expires_at: datetime | None = None
    last_used_at: datetime | None = None


class TokenCreated(TokenOut):
    token: str = Field(description="the bearer token; shown once, only its hash is stored")


class TokenList(_Out):
    items: list[TokenOut]


class Problem(BaseModel):
    """Error body: ``detail`` is a message, or FastAPI's list of validation errors (422)."""

    detail: Any
