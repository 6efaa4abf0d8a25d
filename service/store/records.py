"""Plain result records of the repository (pydantic, so the API can return them as they are)."""
from __future__ import annotations

from datetime import datetime, timezone

from pydantic import BaseModel, Field


def ns_to_datetime(t_ns: int) -> datetime:
    """UTC nanoseconds since the epoch -> aware datetime (microsecond resolution)."""
    return datetime.fromtimestamp(t_ns // 1000 / 1e6, tz=timezone.utc)


def to_ns(t: datetime | int | None) -> int | None:
    """Aware datetime or integer nanoseconds -> integer UTC nanoseconds (None passes)."""
    if t is None or isinstance(t, int):
        return t
    if isinstance(t, datetime):
        if t.tzinfo is None:
            raise ValueError(f"naive datetime {t!r}: give times in UTC with a timezone")
        delta = t.astimezone(timezone.utc) - datetime(1970, 1, 1, tzinfo=timezone.utc)
        return (delta.days * 86_400 + delta.seconds) * 1_000_000_000 + delta.microseconds * 1000
    raise TypeError(f"time must be a datetime or integer nanoseconds, got {type(t).__name__}")


class MachineOut(BaseModel):
    id: int
    site: str
    name: str
    type: str | None
    points: list[str] = Field(default_factory=list)
    last_t_ns: int | None = Field(None, description="time of the newest pole seen [UTC ns]")


class PoleRecord(BaseModel):
    id: int
    machine_id: int
    point_id: int
    point: str
    window_id: int
    t_ns: int = Field(description="window start, UTC ns since the epoch")
    t: datetime
    speed_rpm: float
    ok: bool
    channel: str
    mode: int
    f_hz: float
    zeta: float
    re: float
    im: float
    f_sd: float
    zeta_sd: float
    harmonic: int
    cov_z: list[list[float]]
    cov_fz: list[list[float]]


class PolePage(BaseModel):
    items: list[PoleRecord]
    next_cursor: str | None = Field(None, description="pass as cursor= for the next page; None: last page")


class ZetaBelowRow(BaseModel):
    """A machine whose damping fell below a floor in a time range."""

    machine_id: int
    site: str
    machine: str
    mode: int
    min_zeta: float
    n: int = Field(description="poles below the floor")
    first_t_ns: int
    last_t_ns: int


class TrendRow(BaseModel):
    """Poles of one (point, channel, mode) aggregated over one time bucket."""

    point_id: int
    channel: str
    mode: int
    t_ns: int = Field(description="bucket start [UTC ns]")
    n: int
    f_hz_mean: float
    f_hz_min: float
    f_hz_max: float
    zeta_mean: float
    zeta_min: float


class FleetRow(BaseModel):
    """One machine and mode over a fleet time window."""

    machine_id: int
    site: str
    machine: str
    mode: int
    n: int
    f_hz_mean: float
    zeta_mean: float
    zeta_min: float
    last_t_ns: int
