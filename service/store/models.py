"""SQLAlchemy 2 models of the pole store.

Times: high-volume rows (windows, poles, mode tracks, runs) keep UTC nanoseconds since the epoch as
BIGINT (``*_ns``), exactly what the wire carries, so SQLite and PostgreSQL compare and index them the
same way and the PostgreSQL pole table can be range-partitioned on an integer. Human-facing rows
(alarms, audit, reports, tokens) use :class:`UTCDateTime`, timezone-aware UTC in and out.

Units: Hz, damping ratio [-], z-plane coordinates, rpm only in ``speed_rpm`` (labelled).

The schema itself is created by the alembic migrations in ``service/store/migrations``; on
PostgreSQL the ``poles`` table is partitioned by range of ``t_ns`` there (see the migration), which
these models do not need to know.
"""
from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    CheckConstraint,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship
from sqlalchemy.types import TypeDecorator

# SQLite only auto-numbers an "INTEGER PRIMARY KEY"; PostgreSQL gets 64-bit ids.
BigId = BigInteger().with_variant(Integer, "sqlite")

ROLES = ("viewer", "operator", "engineer", "admin")


class UTCDateTime(TypeDecorator):
    """Timezone-aware UTC datetimes on every backend (SQLite stores them naive, in UTC)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Any) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError(f"naive datetime {value!r}: PoleWatch stores UTC-aware times only")
        value = value.astimezone(UTC)
        return value.replace(tzinfo=None) if dialect.name == "sqlite" else value

    def process_result_value(self, value: datetime | None, dialect: Any) -> datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


def utcnow() -> datetime:
    return datetime.now(UTC)


class Base(DeclarativeBase):
    type_annotation_map = {dict[str, Any]: JSON, list[Any]: JSON, datetime: UTCDateTime}


class Site(Base):
    __tablename__ = "sites"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    machines: Mapped[list[Machine]] = relationship(back_populates="site")


class Machine(Base):
    __tablename__ = "machines"
    __table_args__ = (UniqueConstraint("site_id", "name", name="uq_machines_site_name"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    site_id: Mapped[int] = mapped_column(ForeignKey("sites.id", ondelete="CASCADE"))
    name: Mapped[str] = mapped_column(String(64))
    type: Mapped[str | None] = mapped_column(String(64), default=None)
    site: Mapped[Site] = relationship(back_populates="machines")
    points: Mapped[list[Point]] = relationship(back_populates="machine")


class Point(Base):
    """A measurement point (probe pair) on a machine."""

    __tablename__ = "points"
    __table_args__ = (UniqueConstraint("machine_id", "name", name="uq_points_machine_name"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    machine_id: Mapped[int] = mapped_column(ForeignKey("machines.id", ondelete="CASCADE"))
    name: Mapped[str] = mapped_column(String(64))
    machine: Mapped[Machine] = relationship(back_populates="points")


class Run(Base):
    """A transient (startup, coastdown) named by the edge's ``run_id``."""

    __tablename__ = "runs"
    __table_args__ = (UniqueConstraint("machine_id", "run_key", name="uq_runs_machine_key"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    machine_id: Mapped[int] = mapped_column(ForeignKey("machines.id", ondelete="CASCADE"))
    run_key: Mapped[str] = mapped_column(String(128))
    state: Mapped[str] = mapped_column(String(16))
    t_start_ns: Mapped[int] = mapped_column(BigInteger)
    t_end_ns: Mapped[int] = mapped_column(BigInteger)
    rpm_min: Mapped[float] = mapped_column(Float)
    rpm_max: Mapped[float] = mapped_column(Float)
    # 0009 (issue #16): set once the run is over (a window of another run or state, or silence);
    # a closed run is what a diagnosis job is queued for
    closed: Mapped[bool] = mapped_column(Boolean, default=False)


class Window(Base):
    __tablename__ = "windows"
    __table_args__ = (
        UniqueConstraint("point_id", "epoch", "seq", name="uq_windows_point_epoch_seq"),  # 0008 (issue #18)
        Index("ix_windows_t0", "t0_ns"),
        Index("ix_windows_point_id", "point_id", "id"),  # 0008: the latest window of a point
    )

    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    point_id: Mapped[int] = mapped_column(ForeignKey("points.id", ondelete="CASCADE"))
    seq: Mapped[int] = mapped_column(BigInteger)
    epoch: Mapped[int] = mapped_column(BigInteger, default=0)  # the edge's incarnation (0: none), 0008
    t0_ns: Mapped[int] = mapped_column(BigInteger)
    t1_ns: Mapped[int] = mapped_column(BigInteger)
    speed_rpm: Mapped[float] = mapped_column(Float)
    state: Mapped[str] = mapped_column(String(16))
    quality: Mapped[list[Any]] = mapped_column(JSON, default=list)
    ok: Mapped[bool] = mapped_column(Boolean)
    run_id: Mapped[int | None] = mapped_column(ForeignKey("runs.id", ondelete="SET NULL"), default=None)


class WindowSamples(Base):
    """The archived samples of one stored window (migration 0009, issue #16): every window of a
    startup or coastdown, steady-state windows at a configurable decimation. ``data`` is the
    window's float32 block (channel-major, as on the wire) compressed with ``codec``; it reads back
    bit-identical. ``raw_bytes`` is the float32 size, for the size cap and the bench."""

    __tablename__ = "window_samples"
    __table_args__ = (
        UniqueConstraint("window_id", name="uq_window_samples_window"),
        Index("ix_window_samples_run", "run_id", "t0_ns"),
        Index("ix_window_samples_point_t", "point_id", "t0_ns"),
        Index("ix_window_samples_t", "t0_ns"),
    )

    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    window_id: Mapped[int] = mapped_column(ForeignKey("windows.id", ondelete="CASCADE"))
    machine_id: Mapped[int] = mapped_column(Integer)
    point_id: Mapped[int] = mapped_column(Integer)
    run_id: Mapped[int | None] = mapped_column(ForeignKey("runs.id", ondelete="SET NULL"), default=None)
    kind: Mapped[str] = mapped_column(String(16))  # "transient" | "steady"
    t0_ns: Mapped[int] = mapped_column(BigInteger)
    fs: Mapped[float] = mapped_column(Float)  # [Hz]
    n: Mapped[int] = mapped_column(Integer)
    channels: Mapped[list[Any]] = mapped_column(JSON)
    units: Mapped[list[Any]] = mapped_column(JSON)
    codec: Mapped[str] = mapped_column(String(32))
    raw_bytes: Mapped[int] = mapped_column(Integer)
    data: Mapped[bytes] = mapped_column(LargeBinary)


class WindowOrder(Base):
    """1X/2X (order ``order_n``) amplitude and phase of one channel of one window (migration 0009,
    issue #16): the complex amplitude ``re + j im`` [m] of the order's component referred to the
    keyphasor (phase lag convention in docs), its amplitude [m] and phase [rad], with their standard
    deviations. Machine, point, run, time and speed are copied from the window (no joins)."""

    __tablename__ = "window_orders"
    __table_args__ = (
        UniqueConstraint("window_id", "channel", "order_n", name="uq_window_orders_window_channel_order"),
        Index("ix_window_orders_run", "run_id", "t_ns"),
        Index("ix_window_orders_point_t", "point_id", "t_ns"),
    )

    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    window_id: Mapped[int] = mapped_column(BigInteger)  # no FK, as poles: cheap bulk loads
    machine_id: Mapped[int] = mapped_column(Integer)
    point_id: Mapped[int] = mapped_column(Integer)
    run_id: Mapped[int | None] = mapped_column(Integer, default=None)
    t_ns: Mapped[int] = mapped_column(BigInteger)
    speed_rpm: Mapped[float] = mapped_column(Float)
    ok: Mapped[bool] = mapped_column(Boolean)
    channel: Mapped[str] = mapped_column(String(16))
    order_n: Mapped[int] = mapped_column(Integer)
    re: Mapped[float] = mapped_column(Float)  # [m]
    im: Mapped[float] = mapped_column(Float)  # [m]
    amp_m: Mapped[float] = mapped_column(Float)
    phase_rad: Mapped[float] = mapped_column(Float)
    amp_sd: Mapped[float | None] = mapped_column(Float, default=None)
    phase_sd: Mapped[float | None] = mapped_column(Float, default=None)


class Runout(Base):
    """Slow-roll runout vector of one order of one channel of a point (migration 0009, issue #16):
    learned at low speed by the worker or set by an engineer; subtracted from the order vectors
    where a caller asks (``?compensate=true``)."""

    __tablename__ = "runouts"
    __table_args__ = (UniqueConstraint("point_id", "channel", "order_n", name="uq_runouts_point_channel_order"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    machine_id: Mapped[int] = mapped_column(ForeignKey("machines.id", ondelete="CASCADE"))
    point_id: Mapped[int] = mapped_column(ForeignKey("points.id", ondelete="CASCADE"))
    channel: Mapped[str] = mapped_column(String(16))
    order_n: Mapped[int] = mapped_column(Integer)
    re: Mapped[float] = mapped_column(Float)  # [m]
    im: Mapped[float] = mapped_column(Float)  # [m]
    speed_rpm: Mapped[float | None] = mapped_column(Float, default=None)
    n: Mapped[int] = mapped_column(Integer, default=0)  # windows averaged (0: set by hand)
    source: Mapped[str] = mapped_column(String(16))  # "learned" | "set"
    set_by: Mapped[str | None] = mapped_column(String(128), default=None)
    updated_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class MachineModel(Base):
    """One version of the first-principle model bound to a machine (migration 0009, issue #16):
    a shipped rig (``rig`` = seed-a, seed-b, rk4, ...) or an engineer's TOML (``rig_toml``), and the
    baseline calibration learned from its first healthy runs. Versions are never edited: a change
    is a new row (the audit trail); ``active`` marks the one in use."""

    __tablename__ = "machine_models"
    __table_args__ = (
        UniqueConstraint("machine_id", "version", name="uq_machine_models_machine_version"),
        Index("ix_machine_models_active", "machine_id", "active"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    machine_id: Mapped[int] = mapped_column(ForeignKey("machines.id", ondelete="CASCADE"))
    version: Mapped[int] = mapped_column(Integer)
    rig: Mapped[str] = mapped_column(String(128))
    rig_toml: Mapped[str | None] = mapped_column(Text, default=None)
    calibration: Mapped[dict[str, Any] | None] = mapped_column(JSON, default=None)
    calibration_runs: Mapped[list[Any]] = mapped_column(JSON, default=list)
    reference_run_id: Mapped[int | None] = mapped_column(ForeignKey("runs.id", ondelete="SET NULL"), default=None)
    # the two probes' measuring directions [deg from horizontal towards vertical] (migration 0011); NULL: [0, 90]
    probe_angles_deg: Mapped[list[float] | None] = mapped_column(JSON, default=None)
    active: Mapped[bool] = mapped_column(Boolean, default=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    created_by: Mapped[str] = mapped_column(String(128))
    comment: Mapped[str] = mapped_column(Text, default="")


class DiagnosisJob(Base):
    """A diagnosis of one closed run, queued in the database (migration 0009, issue #16).
    Idempotent by run (unique ``run_id``); claimed with a lease (``lease_owner``, ``lease_until``)
    so a job whose process died is taken again after the lease; one running job per machine.
    ``state``: queued | running | done | failed."""

    __tablename__ = "diagnosis_jobs"
    __table_args__ = (
        UniqueConstraint("run_id", name="uq_diagnosis_jobs_run"),
        Index("ix_diagnosis_jobs_state", "state", "id"),
        Index("ix_diagnosis_jobs_machine_state", "machine_id", "state"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"))
    machine_id: Mapped[int] = mapped_column(ForeignKey("machines.id", ondelete="CASCADE"))
    state: Mapped[str] = mapped_column(String(16), default="queued")
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    model_version: Mapped[int | None] = mapped_column(Integer, default=None)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(UTCDateTime, default=None)
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime, default=None)
    lease_owner: Mapped[str | None] = mapped_column(String(128), default=None)
    lease_until: Mapped[datetime | None] = mapped_column(UTCDateTime, default=None)
    error: Mapped[str | None] = mapped_column(Text, default=None)
    report_id: Mapped[int | None] = mapped_column(ForeignKey("diagnosis_reports.id", ondelete="SET NULL"), default=None)


class Pole(Base):
    """One pole of one channel of one window; machine, point, time and speed are copied from the
    window so history and fleet queries never join. Covariances are symmetric 2x2, kept as their
    three distinct entries."""

    __tablename__ = "poles"
    __table_args__ = (
        Index("ix_poles_machine_t", "machine_id", "t_ns", "id",
              postgresql_include=["point_id", "f_hz", "zeta", "mode", "channel", "ok"]),
        # the migrations are the schema: on PostgreSQL this one is ix_poles_t_id (t_ns, id) (0005)
        Index("ix_poles_t", "t_ns"),
    )

    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    window_id: Mapped[int] = mapped_column(BigInteger)  # no FK: keeps bulk loads and partitions cheap
    machine_id: Mapped[int] = mapped_column(Integer)
    point_id: Mapped[int] = mapped_column(Integer)
    t_ns: Mapped[int] = mapped_column(BigInteger)
    speed_rpm: Mapped[float] = mapped_column(Float)
    ok: Mapped[bool] = mapped_column(Boolean)
    channel: Mapped[str] = mapped_column(String(16))
    mode: Mapped[int] = mapped_column(Integer)
    f_hz: Mapped[float] = mapped_column(Float)
    zeta: Mapped[float] = mapped_column(Float)
    re: Mapped[float] = mapped_column(Float)
    im: Mapped[float] = mapped_column(Float)
    f_sd: Mapped[float] = mapped_column(Float)
    zeta_sd: Mapped[float] = mapped_column(Float)
    harmonic: Mapped[int] = mapped_column(Integer, default=0)
    cov_z_rr: Mapped[float] = mapped_column(Float)
    cov_z_ri: Mapped[float] = mapped_column(Float)
    cov_z_ii: Mapped[float] = mapped_column(Float)
    cov_fz_ff: Mapped[float] = mapped_column(Float)
    cov_fz_fz: Mapped[float] = mapped_column(Float)
    cov_fz_zz: Mapped[float] = mapped_column(Float)


class ModeTrack(Base):
    """Summary of one tracked mode of one channel: first/last sight and running means."""

    __tablename__ = "mode_tracks"
    __table_args__ = (UniqueConstraint("point_id", "channel", "mode", name="uq_mode_tracks_point_channel_mode"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    machine_id: Mapped[int] = mapped_column(ForeignKey("machines.id", ondelete="CASCADE"))
    point_id: Mapped[int] = mapped_column(ForeignKey("points.id", ondelete="CASCADE"))
    channel: Mapped[str] = mapped_column(String(16))
    mode: Mapped[int] = mapped_column(Integer)
    label: Mapped[str | None] = mapped_column(String(64), default=None)
    harmonic: Mapped[int] = mapped_column(Integer, default=0)
    first_t_ns: Mapped[int] = mapped_column(BigInteger)
    last_t_ns: Mapped[int] = mapped_column(BigInteger)
    n: Mapped[int] = mapped_column(Integer)
    f_sum: Mapped[float] = mapped_column(Float)
    zeta_sum: Mapped[float] = mapped_column(Float)


class PoleHourly(Base):
    """Hourly rollup of the poles (migration 0004): per machine, point, channel, mode, ok flag and
    UTC hour (``hour`` = t_ns // 3.6e12) the count, sum, sum of squares, min and max of f [Hz] and
    zeta [-], and the last pole time [UTC ns]. Maintained on ingest for new windows only."""

    __tablename__ = "pole_hourly"
    __table_args__ = (Index("ix_pole_hourly_hour", "hour"),)

    machine_id: Mapped[int] = mapped_column(Integer, primary_key=True)
    hour: Mapped[int] = mapped_column(BigInteger, primary_key=True)
    point_id: Mapped[int] = mapped_column(Integer, primary_key=True)
    channel: Mapped[str] = mapped_column(String(16), primary_key=True)
    mode: Mapped[int] = mapped_column(Integer, primary_key=True)
    ok: Mapped[bool] = mapped_column(Boolean, primary_key=True)
    n: Mapped[int] = mapped_column(BigInteger)
    f_sum: Mapped[float] = mapped_column(Float)
    f_sq: Mapped[float] = mapped_column(Float)
    f_min: Mapped[float] = mapped_column(Float)
    f_max: Mapped[float] = mapped_column(Float)
    zeta_sum: Mapped[float] = mapped_column(Float)
    zeta_sq: Mapped[float] = mapped_column(Float)
    zeta_min: Mapped[float] = mapped_column(Float)
    zeta_max: Mapped[float] = mapped_column(Float)
    t_max_ns: Mapped[int] = mapped_column(BigInteger)


class AlarmRule(Base):
    """An alarm rule; ``spec`` is a validated :class:`schemas.alarms.RuleSpec` as JSON.
    ``machine_id`` NULL means every machine."""

    __tablename__ = "alarm_rules"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    machine_id: Mapped[int | None] = mapped_column(ForeignKey("machines.id", ondelete="CASCADE"), default=None)
    name: Mapped[str] = mapped_column(String(128))
    kind: Mapped[str] = mapped_column(String(32))
    enabled: Mapped[bool] = mapped_column(Boolean, default=True)
    spec: Mapped[dict[str, Any]] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class Alarm(Base):
    """The live ISA-18.2 state of one rule on one source (point/channel)."""

    __tablename__ = "alarms"
    __table_args__ = (
        UniqueConstraint("rule_id", "point_id", "channel", name="uq_alarms_rule_source"),
        Index("ix_alarms_machine_state", "machine_id", "state"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    rule_id: Mapped[int] = mapped_column(ForeignKey("alarm_rules.id", ondelete="CASCADE"))
    machine_id: Mapped[int] = mapped_column(ForeignKey("machines.id", ondelete="CASCADE"))
    point_id: Mapped[int] = mapped_column(ForeignKey("points.id", ondelete="CASCADE"))
    channel: Mapped[str] = mapped_column(String(16))
    state: Mapped[str] = mapped_column(String(24))
    level: Mapped[str | None] = mapped_column(String(8), default=None)
    condition: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)  # debounce + rule memory
    value: Mapped[float | None] = mapped_column(Float, default=None)
    class_name: Mapped[str | None] = mapped_column(String(128), default=None)
    shelved_until: Mapped[datetime | None] = mapped_column(UTCDateTime, default=None)
    active_since: Mapped[datetime | None] = mapped_column(UTCDateTime, default=None)
    acked_by: Mapped[str | None] = mapped_column(String(128), default=None)
    acked_at: Mapped[datetime | None] = mapped_column(UTCDateTime, default=None)
    updated_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class AlarmEvent(Base):
    """Audit trail: one row per alarm transition. ``id`` is the event cursor (SSE id); on
    PostgreSQL it is assigned in commit order from :class:`AlarmEventCounter` (migration 0003)."""

    __tablename__ = "alarm_events"
    __table_args__ = (Index("ix_alarm_events_alarm", "alarm_id"), Index("ix_alarm_events_machine", "machine_id", "id"))

    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    alarm_id: Mapped[int] = mapped_column(ForeignKey("alarms.id", ondelete="CASCADE"))
    rule_id: Mapped[int] = mapped_column(Integer)
    machine_id: Mapped[int] = mapped_column(Integer)
    t: Mapped[datetime] = mapped_column(UTCDateTime)
    event: Mapped[str] = mapped_column(String(24))
    from_state: Mapped[str] = mapped_column(String(24))
    to_state: Mapped[str] = mapped_column(String(24))
    level: Mapped[str | None] = mapped_column(String(8), default=None)
    value: Mapped[float | None] = mapped_column(Float, default=None)
    class_name: Mapped[str | None] = mapped_column(String(128), default=None)
    user: Mapped[str | None] = mapped_column(String(128), default=None)
    comment: Mapped[str | None] = mapped_column(Text, default=None)
    message: Mapped[str] = mapped_column(Text, default="")


class AlarmEventCounter(Base):
    """The one-row counter ``alarm_events.id`` is taken from on PostgreSQL (migration 0003's
    trigger), so event ids become visible in commit order; ``n`` is the last id handed out."""

    __tablename__ = "alarm_event_counter"
    __table_args__ = (CheckConstraint("id = 1", name="ck_alarm_event_counter_one_row"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    n: Mapped[int] = mapped_column(BigInteger)


class ReferenceClassRow(Base):
    """A reference class (healthy or named fault) in the :class:`schemas.classes.ReferenceClass`
    format. ``machine_id`` NULL: a fleet-wide class."""

    __tablename__ = "reference_classes"
    __table_args__ = (UniqueConstraint("machine_id", "name", name="uq_reference_classes_machine_name"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    machine_id: Mapped[int | None] = mapped_column(ForeignKey("machines.id", ondelete="CASCADE"), default=None)
    name: Mapped[str] = mapped_column(String(128))
    features: Mapped[list[Any]] = mapped_column(JSON)
    mean: Mapped[list[Any]] = mapped_column(JSON)
    cov: Mapped[list[Any]] = mapped_column(JSON)
    n: Mapped[int] = mapped_column(Integer)
    source: Mapped[str] = mapped_column(String(256))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class DiagnosisReport(Base):
    __tablename__ = "diagnosis_reports"
    __table_args__ = (Index("ix_diagnosis_reports_machine", "machine_id", "created_at"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    machine_id: Mapped[int] = mapped_column(ForeignKey("machines.id", ondelete="CASCADE"))
    run_id: Mapped[int | None] = mapped_column(ForeignKey("runs.id", ondelete="SET NULL"), default=None)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    kind: Mapped[str] = mapped_column(String(32))
    cause: Mapped[str | None] = mapped_column(String(128), default=None)
    gain: Mapped[float | None] = mapped_column(Float, default=None)  # 0009: held-out gain of the named cause
    summary: Mapped[str] = mapped_column(Text, default="")
    body: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)


class ApiToken(Base):
    """API tokens, stored hashed (the API owns hashing and checking)."""

    __tablename__ = "api_tokens"
    __table_args__ = (CheckConstraint("role IN ('viewer','operator','engineer','admin')", name="ck_api_tokens_role"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(128))
    token_hash: Mapped[str] = mapped_column(String(128), unique=True)
    role: Mapped[str] = mapped_column(String(16))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    expires_at: Mapped[datetime | None] = mapped_column(UTCDateTime, default=None)
    revoked_at: Mapped[datetime | None] = mapped_column(UTCDateTime, default=None)
    last_used_at: Mapped[datetime | None] = mapped_column(UTCDateTime, default=None)


class StreamTicket(Base):
    """A single-use, short-lived credential for one SSE/WebSocket URL (migration 0007)."""

    __tablename__ = "api_stream_tickets"
    __table_args__ = (Index("ix_api_stream_tickets_expires_at", "expires_at"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    ticket_hash: Mapped[str] = mapped_column(String(128), unique=True)
    token_id: Mapped[int] = mapped_column(ForeignKey("api_tokens.id", ondelete="CASCADE"))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    expires_at: Mapped[datetime] = mapped_column(UTCDateTime)
    used_at: Mapped[datetime | None] = mapped_column(UTCDateTime, default=None)
