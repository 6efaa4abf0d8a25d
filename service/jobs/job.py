"""One diagnosis job: the run's archived samples through ``diagnose_record`` against the machine's
model, then report + job done + advisory in one transaction.

The diagnosis is the code of ``polewatch diagnose --measured``: the record (t [s], x, y [m], key)
from :func:`service.store.archive.run_record`, ``diagnose_record(t, x, y, key, rig, reference=...)``
and ``Diagnosis.to_dict()`` as the body. What the service adds: the rig comes from the machine's
active model version, the calibration bounds from that version's baseline (when learned,
:mod:`service.jobs.baseline`), the reference from its ``reference_run_id``.

A bad run (no samples, too short, no keyphasor...) raises ``ValueError``/``LookupError``: the job
fails with that text and is not retried. The store is written only if this process still holds
the job's lease (:func:`service.jobs.queue.take_for_finish`): a run is never reported twice.
"""
from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime

from sqlalchemy import select

from schemas.alarms import AlarmEventOut
from schemas.models import DiagnosisMessage
from service.jobs import baseline, queue, record
from service.jobs.alarm import raise_or_clear
from service.jobs.body import report_body
from service.jobs.rigs import rig_argument
from service.store import diagnoses
from service.store import machine_models as mm
from service.store import models as m

log = logging.getLogger("polewatch.diagnoser")


class BadRun(ValueError):
    """The run cannot be diagnosed (its text says why); not worth a retry."""


@dataclass
class Outcome:
    state: str  # done | lost (the lease went to another process: nothing stored)
    cause: str | None = None
    gain: float | None = None
    report_id: int | None = None
    seconds: float = 0.0
    message: DiagnosisMessage | None = None
    events: list[AlarmEventOut] = field(default_factory=list)


def _record(loader, session, run_id: int) -> dict:
    return record.load(session, run_id, loader)


def _point_id(session, machine_id: int, point: str | None) -> tuple[int, str]:
    q = select(m.Point.id, m.Point.name).where(m.Point.machine_id == machine_id)
    if point is not None:
        q = q.where(m.Point.name == point)
    row = session.execute(q.order_by(m.Point.id).limit(1)).first()
    if row is None:
        raise BadRun(f"machine {machine_id} has no point {point!r}")
    return row[0], row[1]


def learn_explicit_baseline(session_factory, version: m.MachineModel, rig: str, loader) -> None:
    """Calibrate a pending version's explicit baseline runs (ids) and store the baseline once."""
    ids = baseline.pending_count(version.calibration)
    if not isinstance(ids, list):
        return
    cals = []
    with session_factory() as s:
        for rid in ids:
            cals.append(baseline.calibrate_record(_record(loader, s, rid), rig, mm.probe_angles(version)))
    with session_factory() as s:
        mm.set_baseline(s, version.id, baseline.aggregate(cals, ids, now=datetime.now(UTC)), ids)
        s.commit()


def run_job(session_factory, c: queue.Claim, *, loader: Callable | None = None, default_rig: str | None = None,
            now: Callable[[], datetime] = lambda: datetime.now(UTC), diagnose_kw: dict | None = None) -> Outcome:
    """Diagnose the claimed job's run and store the result (see module docstring)."""
    import time

    from service.diagnosis.diagnose import diagnose_record

    t_start = time.perf_counter()
    with session_factory() as s:
        run = s.get(m.Run, c.run_id)
        if run is None:
            raise BadRun(f"run {c.run_id} no longer exists")
        run_key, run_state, machine_id = run.run_key, run.state, run.machine_id
        site, machine = s.execute(select(m.Site.name, m.Machine.name).join(m.Site)
                                  .where(m.Machine.id == machine_id)).one()
        version = mm.active_model(s, machine_id)
        if version is None and default_rig is None:
            raise BadRun(f"machine {machine}: no model bound (PUT /api/v1/machines/{machine_id}/model)")
    rig = rig_argument(version.rig, version.rig_toml) if version is not None else str(default_rig)
    if version is not None and isinstance(baseline.pending_count(version.calibration), list):
        learn_explicit_baseline(session_factory, version, rig, loader)
        with session_factory() as s:
            version = mm.active_model(s, machine_id)
    cal = version.calibration if version is not None else None
    bounds = baseline.bounds(cal)
    ref_id = version.reference_run_id if version is not None else None
    ref_error = None
    with session_factory() as s:  # a short read transaction: the diagnosis holds none
        rec = _record(loader, s, c.run_id)
        ref = None
        if ref_id is not None and ref_id != c.run_id:
            try:
                ref = _record(loader, s, ref_id)
            except (LookupError, ValueError) as exc:  # e.g. its samples were pruned: diagnose without it, say so
                ref_error = f"reference run {ref_id} not used: {exc}"
    diag = diagnose_record(rec["t"], rec["x"], rec["y"], rec["key"], rig, reference=ref, bounds=bounds,
                           probe_angles_deg=mm.probe_angles(version), **(diagnose_kw or {}))
    seconds = time.perf_counter() - t_start
    job = {"run_id": c.run_id, "model_version": version.version if version is not None else None,
           "reference_run_id": ref_id if ref is not None else None, "baseline": bounds is not None,
           "bounds": ({"f0": list(bounds.f0), "zeta": list(bounds.zeta)} if bounds is not None else None),
           "rig": version.rig if version is not None else str(default_rig), "point": rec["point"],
           "attempt": c.attempts, "seconds": seconds,
           "windows": rec["windows"], "windows_masked": rec["windows_masked"], "reference_error": ref_error}
    body = report_body(diag, job)
    t_done = now()
    summary = f"{diag.cause} (gain {diag.gain:.2f})"
    with session_factory() as s:
        if not queue.take_for_finish(s, c, model_version=job["model_version"], now=t_done):
            s.rollback()
            log.warning("job %s (run %s): lease lost while diagnosing; result discarded", c.id, c.run_id)
            return Outcome("lost", seconds=seconds)
        point_id, point = _point_id(s, machine_id, rec["point"])
        events = raise_or_clear(s, machine_id=machine_id, point_id=point_id, run_id=c.run_id, cause=diag.cause,
                                gain=diag.gain, names=(site, machine, point), run_label=f"{run_state} {run_key}",
                                now=t_done)
        # the report goes in late: on PostgreSQL its id comes from a counter row locked until the
        # commit (migration 0010, report ids in commit order for the streams)
        rid = diagnoses.save_run_report(s, machine_id=machine_id, run_id=c.run_id, cause=diag.cause, gain=diag.gain,
                                        summary=summary, body=body, now=t_done)
        queue.set_report(s, c.id, rid)
        if version is not None and bounds is None:
            _maybe_learn_baseline(s, version, t_done)
        s.commit()
    msg = DiagnosisMessage(report_id=rid, run_id=c.run_id, run_key=run_key, run_state=run_state, machine_id=machine_id,
                           site=site, machine=machine, point=point, cause=diag.cause, gain=diag.gain, summary=summary,
                           model_version=job["model_version"], t=t_done)
    return Outcome("done", diag.cause, diag.gain, rid, seconds, msg, events)


def _maybe_learn_baseline(s, version: m.MachineModel, now: datetime) -> None:
    """A count baseline: once N runs were diagnosed ``none`` against the version, learn it."""
    n = baseline.pending_count(version.calibration)
    if not isinstance(n, int) or n <= 0:
        return
    found = diagnoses.healthy_runs(s, version.machine_id, version.version, n)
    if len(found) >= n:
        ids = [r for r, _ in found]
        if mm.set_baseline(s, version.id, baseline.aggregate([c for _, c in found], ids, now=now), ids):
            log.info("machine %s model v%s: baseline learned from runs %s", version.machine_id, version.version, ids)
