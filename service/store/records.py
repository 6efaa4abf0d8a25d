"""Plain result records of the store's readers (slots dataclasses: a page builds up to 10^4 of
them, ~1 us each; the API turns them into its response models, ``schemas.api``).

Times are UTC nanoseconds (``*_t_ns``, ``t_ns``) or aware datetimes (``t``); units SI (Hz, -),
speed in rpm where a name says so.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime


@dataclass(slots=True)
class PoleRecord:
    """One stored pole, with its point, machine and site names."""

    id: int
    machine_id: int
    point_id: int
    point: str
    window_id: int
    t_ns: int  # window start, UTC ns since the epoch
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
    site: str
    machine: str
    machine_type: str | None
    n: int = 1  # poles behind this row (pages of raw poles: 1)


@dataclass(slots=True)
class BucketRecord:
    """Mean f, zeta, their sds and speed of one (machine, point, channel, mode) over one time
    bucket ``[bucket * width, (bucket + 1) * width)``; ``t_ns`` is its first pole's time."""

    bucket: int
    t_ns: int
    t: datetime
    machine_id: int
    site: str
    machine: str
    machine_type: str | None
    point: str
    channel: str
    mode: int
    f_hz: float
    zeta: float
    f_sd: float
    zeta_sd: float
    speed_rpm: float
    harmonic: int  # the largest in the bucket
    ok: bool  # every pole in the bucket OK
    n: int


@dataclass(slots=True)
class PolePage:
    """One keyset page; ``next_cursor`` is passed back as ``cursor=`` (None: last page)."""

    items: list = field(default_factory=list)
    next_cursor: str | None = None


@dataclass(slots=True)
class ZetaBelowRow:
    """A machine whose damping fell below a floor in a time range."""

    machine_id: int
    site: str
    machine: str
    mode: int
    min_zeta: float
    n: int  # poles below the floor
    first_t_ns: int
    last_t_ns: int


@dataclass(slots=True)
class TrendRow:
    """Poles of one (point, channel, mode) aggregated over one time bucket."""

    point_id: int
    channel: str
    mode: int
    t_ns: int  # bucket start [UTC ns]
    n: int
    f_hz_mean: float
    f_hz_min: float
    f_hz_max: float
    zeta_mean: float
    zeta_min: float


@dataclass(slots=True)
class FleetRow:
    """One machine and mode over a fleet time window."""

    machine_id: int
    site: str
    machine: str
    machine_type: str | None
    mode: int
    n: int
    f_hz_mean: float
    f_hz_min: float
    f_hz_max: float
    zeta_mean: float
    zeta_min: float
    zeta_max: float
    first_t_ns: int
    last_t_ns: int
