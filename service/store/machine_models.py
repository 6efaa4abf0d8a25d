"""Machine model versions (table ``machine_models``): bind, read, list, and the one-time baseline.

A PUT of a machine's model inserts a new version (``version`` = last + 1) and makes it the only
active one; a version's rig, TOML and baseline request are never changed afterwards (the audit
trail). Its ``calibration`` JSON carries the baseline request and, once learned, the baseline:

    {"status": "pending" | "calibrated" | "none", "baseline_runs": N | [run ids], ...learned values}

The learned values are written once (:func:`set_baseline`, by the diagnoser), never edited; a new
calibration is a new version. Rig validation (the TOML against the physics loader) is the caller's:
the store imports no physics. None of these functions commits.
"""
from __future__ import annotations

from datetime import datetime

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from schemas.models import DEFAULT_PROBE_ANGLES, MachineModelOut
from service.store import models as m


def active_model(session: Session, machine_id: int) -> m.MachineModel | None:
    """The machine's model in use, or None when none is bound."""
    return session.execute(select(m.MachineModel).where(m.MachineModel.machine_id == machine_id,
                                                        m.MachineModel.active.is_(True))
                           .order_by(m.MachineModel.version.desc()).limit(1)).scalar_one_or_none()


def get_version(session: Session, machine_id: int, version: int) -> m.MachineModel | None:
    return session.execute(select(m.MachineModel).where(m.MachineModel.machine_id == machine_id,
                                                        m.MachineModel.version == version)).scalar_one_or_none()


def list_versions(session: Session, machine_id: int) -> list[m.MachineModel]:
    """Every version of the machine's model, newest first."""
    return list(session.execute(select(m.MachineModel).where(m.MachineModel.machine_id == machine_id)
                                .order_by(m.MachineModel.version.desc())).scalars())


def bind_model(session: Session, machine_id: int, *, rig: str, rig_toml: str | None, created_by: str,
               comment: str = "", baseline_runs: int | list[int] = 0, reference_run_id: int | None = None,
               probe_angles_deg: tuple[float, float] | None = None, now: datetime) -> m.MachineModel:
    """A new active version of the machine's model; the previous active one is kept, inactive.

    LookupError when the machine, a baseline run or the reference run is not this machine's.
    Concurrent binds of one machine are serialised on the machine row (FOR UPDATE on PostgreSQL;
    SQLite has one writer anyway), so versions never collide.
    """
    machine = session.execute(select(m.Machine).where(m.Machine.id == machine_id).with_for_update()).scalar_one_or_none()
    if machine is None:
        raise LookupError(f"no machine with id {machine_id}")
    wanted = ([reference_run_id] if reference_run_id is not None else []) + \
        (list(baseline_runs) if isinstance(baseline_runs, list) else [])
    if wanted:
        found = set(session.execute(select(m.Run.id).where(m.Run.id.in_(wanted), m.Run.machine_id == machine_id)).scalars())
        missing = sorted(set(wanted) - found)
        if missing:
            raise LookupError(f"run(s) {missing} are not runs of machine {machine_id}")
    last = session.execute(select(func.max(m.MachineModel.version)).where(m.MachineModel.machine_id == machine_id)).scalar()
    session.execute(update(m.MachineModel).where(m.MachineModel.machine_id == machine_id,
                                                 m.MachineModel.active.is_(True)).values(active=False))
    status = "none" if baseline_runs == 0 else "pending"
    row = m.MachineModel(machine_id=machine_id, version=(last or 0) + 1, rig=rig, rig_toml=rig_toml,
                         calibration={"status": status, "baseline_runs": baseline_runs},
                         calibration_runs=[], reference_run_id=reference_run_id, active=True, created_at=now,
                         probe_angles_deg=[float(a) for a in probe_angles_deg] if probe_angles_deg is not None else None,
                         created_by=created_by, comment=comment)
    session.add(row)
    session.flush()
    return row


def set_baseline(session: Session, model_id: int, values: dict, runs: list[int]) -> bool:
    """Write a pending version's learned baseline, once: True if written, False if it was no longer
    pending (another diagnoser got there first; the first one stays)."""
    row = session.execute(select(m.MachineModel).where(m.MachineModel.id == model_id).with_for_update()).scalar_one()
    cal = dict(row.calibration or {})
    if cal.get("status") != "pending":
        return False
    row.calibration = {**cal, **values, "status": "calibrated"}
    row.calibration_runs = list(runs)
    session.flush()
    return True


def probe_angles(row: m.MachineModel | None) -> tuple[float, float]:
    """The version's probe angles [deg]; (0, 90) when none were given (versions before migration 0011)."""
    a = row.probe_angles_deg if row is not None else None
    return (float(a[0]), float(a[1])) if a else DEFAULT_PROBE_ANGLES


def model_out(row: m.MachineModel) -> MachineModelOut:
    cal = dict(row.calibration or {})
    status = cal.pop("status", "none")
    baseline = cal.pop("baseline_runs", 0)
    return MachineModelOut(id=row.id, machine_id=row.machine_id, version=row.version, active=row.active, rig=row.rig,
                           rig_toml=row.rig_toml, baseline_runs=baseline, calibration_status=status,
                           calibration=cal or None, calibration_runs=list(row.calibration_runs or []),
                           reference_run_id=row.reference_run_id, probe_angles_deg=probe_angles(row),
                           created_at=row.created_at,
                           created_by=row.created_by, comment=row.comment)
