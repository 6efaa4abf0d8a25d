"""Read side of runs and their diagnoses (issue #16): runs of a machine with the status of their
diagnosis job and the cause and gain of its report, one run, a run's report body, the fleet's last
diagnosis per machine, and reports after a cursor for the streams.

The writers are elsewhere (the worker makes runs, ``service.jobs`` queues jobs, ``diagnoses.py``
stores reports); this module only reads. Pages are keyset pages, newest run first, cursor
``"<t_start_ns>.<id>"`` (the store's one codec, :mod:`service.store.paging`). A run's report is the
one its job points at (``diagnosis_jobs.report_id``), else the newest ``kind="run"`` report naming
the run. Report ids are the stream cursor: migration 0010 makes them visible in commit order.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy import and_, func, or_, select
from sqlalchemy.orm import Session

from schemas.runs import DiagnosisOut, DiagnosisStatus, MachineDiagnosis, RunDiagnosis, RunOut, RunPage
from service.store import models as m
from service.store.paging import check_limit, decode_cursor, encode_cursor
from service.store.times import NS, ns_to_datetime

R, J, Rep = m.Run, m.DiagnosisJob, m.DiagnosisReport
REPORT_KIND = "run"


@dataclass(frozen=True)
class ReportBody:
    """A run's stored report: its id and body (the ``polewatch diagnose`` JSON + curves + job)."""

    report_id: int
    body: dict[str, Any]


class NoDiagnosis(LookupError):
    """The run exists but has no stored report; ``status`` says where its job is."""

    def __init__(self, run_id: int, status: DiagnosisStatus, error: str | None = None) -> None:
        self.run_id, self.status, self.error = run_id, status, error
        why = {DiagnosisStatus.none: "no diagnosis job yet (the run is not closed, or was never queued)",
               DiagnosisStatus.queued: "its diagnosis job is queued",
               DiagnosisStatus.running: "its diagnosis job is running",
               DiagnosisStatus.failed: f"its diagnosis job failed{': ' + error if error else ''}",
               DiagnosisStatus.done: "its diagnosis job is done but the report is gone"}[status]
        super().__init__(f"run {run_id} has no diagnosis: {why}")


def _names(session: Session, machine_ids: set[int]) -> dict[int, tuple[str, str, str | None]]:
    if not machine_ids:
        return {}
    q = (select(m.Machine.id, m.Site.name, m.Machine.name, m.Machine.type).join(m.Site)
         .where(m.Machine.id.in_(machine_ids)))
    return {i: (site, name, type_) for i, site, name, type_ in session.execute(q)}


def _run_reports(session: Session, runs: Sequence[m.Run], jobs: dict[int, m.DiagnosisJob]) -> dict[int, m.DiagnosisReport]:
    """{run_id: report} for ``runs``: the job's report, else the newest run report naming the run."""
    by_job = {j.report_id: rid for rid, j in jobs.items() if j.report_id is not None}
    out: dict[int, m.DiagnosisReport] = {}
    if by_job:
        for rep in session.execute(select(Rep).where(Rep.id.in_(by_job))).scalars():
            out[by_job[rep.id]] = rep
    rest = [r.id for r in runs if r.id not in out]
    if rest:
        # reports have no run_id index: go through the (machine_id, created_at) one
        machines = {r.machine_id for r in runs}
        newest = (select(func.max(Rep.id)).where(Rep.machine_id.in_(machines), Rep.run_id.in_(rest),
                                                 Rep.kind == REPORT_KIND).group_by(Rep.run_id))
        for rep in session.execute(select(Rep).where(Rep.id.in_(newest))).scalars():
            out[rep.run_id] = rep
    return out


def _diagnosis(job: m.DiagnosisJob | None, rep: m.DiagnosisReport | None) -> RunDiagnosis:
    if job is None:
        status = DiagnosisStatus.done if rep is not None else DiagnosisStatus.none
        return RunDiagnosis(status=status, cause=rep and rep.cause, gain=rep and rep.gain,
                            report_id=rep and rep.id, finished_at=rep and rep.created_at)
    return RunDiagnosis(status=DiagnosisStatus(job.state), cause=rep and rep.cause, gain=rep and rep.gain,
                        report_id=rep and rep.id, finished_at=job.finished_at, attempts=job.attempts or 0,
                        error=job.error if job.state == DiagnosisStatus.failed.value else None)


def _run_out(session: Session, runs: Sequence[m.Run]) -> list[RunOut]:
    ids = [r.id for r in runs]
    if not ids:
        return []
    jobs = {j.run_id: j for j in session.execute(select(J).where(J.run_id.in_(ids))).scalars()}
    reports = _run_reports(session, runs, jobs)
    counts = dict(session.execute(select(m.WindowSamples.run_id, func.count()).where(m.WindowSamples.run_id.in_(ids))
                                  .group_by(m.WindowSamples.run_id)).all())
    names = _names(session, {r.machine_id for r in runs})
    out = []
    for r in runs:
        site, machine, _ = names.get(r.machine_id, ("", "", None))
        out.append(RunOut(
            id=r.id, machine_id=r.machine_id, site=site, machine=machine, run_key=r.run_key, state=r.state,
            t_start=ns_to_datetime(r.t_start_ns), t_end=ns_to_datetime(r.t_end_ns), t_start_ns=r.t_start_ns,
            t_end_ns=r.t_end_ns, duration_s=(r.t_end_ns - r.t_start_ns) / NS, rpm_min=r.rpm_min, rpm_max=r.rpm_max,
            closed=bool(r.closed), n_windows=counts.get(r.id, 0),
            diagnosis=_diagnosis(jobs.get(r.id), reports.get(r.id))))
    return out


def run_page(session: Session, machine_id: int, *, limit: int = 100, cursor: str | None = None,
             status: DiagnosisStatus | None = None, cause: str | None = None) -> RunPage:
    """One keyset page of a machine's runs, newest first. ``status`` / ``cause`` keep only runs whose
    diagnosis is in that status / names that cause (``status=none``: runs with no job)."""
    limit = check_limit(limit)
    q = select(R).where(R.machine_id == machine_id)
    if status is not None:
        has_job = select(J.id).where(J.run_id == R.id).exists()
        if status is DiagnosisStatus.none:
            q = q.where(~has_job)
        else:
            q = q.where(select(J.id).where(J.run_id == R.id, J.state == status.value).exists())
    if cause is not None:
        q = q.where(select(Rep.id).where(Rep.machine_id == machine_id, Rep.run_id == R.id, Rep.kind == REPORT_KIND,
                                         Rep.cause == cause).exists())
    if cursor is not None:
        ct, cid = decode_cursor(cursor)
        q = q.where(R.t_start_ns <= ct, or_(R.t_start_ns < ct, and_(R.t_start_ns == ct, R.id < cid)))
    runs = list(session.execute(q.order_by(R.t_start_ns.desc(), R.id.desc()).limit(limit + 1)).scalars())
    more = len(runs) > limit
    runs = runs[:limit]
    nxt = encode_cursor(runs[-1].t_start_ns, runs[-1].id) if more else None
    return RunPage(items=_run_out(session, runs), next_cursor=nxt)


def get_run(session: Session, run_id: int) -> RunOut | None:
    row = session.get(R, run_id)
    return _run_out(session, [row])[0] if row is not None else None


def run_report(session: Session, run_id: int) -> ReportBody:
    """The stored report of a run. LookupError naming the run when there is no such run;
    :class:`NoDiagnosis` (a LookupError carrying the job's status) while it has no report."""
    row = session.get(R, run_id)
    if row is None:
        raise LookupError(f"run {run_id} not found")
    job = session.execute(select(J).where(J.run_id == run_id)).scalar_one_or_none()
    rep = _run_reports(session, [row], {run_id: job} if job is not None else {}).get(run_id)
    if rep is None:
        d = _diagnosis(job, None)
        raise NoDiagnosis(run_id, d.status, job.error if job is not None else None)
    return ReportBody(rep.id, finite(rep.body or {}))


def finite(v: Any) -> Any:
    """``v`` with every non-finite float replaced by None (JSON has no NaN; the body keeps gaps as NaN
    when a writer forgot to)."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: finite(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [finite(x) for x in v]
    return v


# -- reports as diagnoses (fleet, streams) --------------------------------------------------
def _diagnosis_out(session: Session, reps: Sequence[m.DiagnosisReport]) -> list[DiagnosisOut]:
    names = _names(session, {r.machine_id for r in reps})
    run_ids = {r.run_id for r in reps if r.run_id is not None}
    keys = dict(session.execute(select(R.id, R.run_key).where(R.id.in_(run_ids))).all()) if run_ids else {}
    out = []
    for r in reps:
        site, machine, _ = names.get(r.machine_id, ("", "", None))
        job = (r.body or {}).get("job") or {}
        out.append(DiagnosisOut(
            id=r.id, machine_id=r.machine_id, site=site, machine=machine, run_id=r.run_id,
            run_key=keys.get(r.run_id) if r.run_id is not None else None, cause=r.cause,
            gain=finite(r.gain), summary=r.summary or "", created_at=r.created_at,
            model_version=job.get("model_version") if isinstance(job, dict) else None,
            reference_run_id=job.get("reference_run_id") if isinstance(job, dict) else None))
    return out


def reports_after(session: Session, after_id: int, *, machine_id: int | None = None,
                  limit: int = 500) -> list[DiagnosisOut]:
    """Run diagnoses with id > ``after_id`` in id order (the stream cursor; ids are in commit order)."""
    q = select(Rep).where(Rep.id > after_id, Rep.kind == REPORT_KIND)
    if machine_id is not None:
        q = q.where(Rep.machine_id == machine_id)
    return _diagnosis_out(session, list(session.execute(q.order_by(Rep.id).limit(check_limit(limit))).scalars()))


def latest_report_id(session: Session) -> int:
    """The newest report id (0 when none): where a stream without a cursor starts."""
    return session.scalar(select(func.max(Rep.id))) or 0


def last_diagnoses(session: Session, *, cause: str | None = None, site: str | None = None,
                   machine_type: str | None = None) -> list[MachineDiagnosis]:
    """Each machine with its newest run diagnosis; with ``cause``, only machines whose newest one
    names it (``cause="none"``: the model explained their last run). Machines without any are
    listed (``last`` null) only when no cause is asked for.

    One query: the newest report per machine is a correlated ``ORDER BY created_at DESC, id DESC
    LIMIT 1`` on the (machine_id, created_at) index, one index probe per machine on both backends."""
    newest = (select(Rep.id).where(Rep.machine_id == m.Machine.id, Rep.kind == REPORT_KIND)
              .order_by(Rep.created_at.desc(), Rep.id.desc()).limit(1).correlate(m.Machine).scalar_subquery())
    q = (select(m.Machine.id, m.Site.name, m.Machine.name, m.Machine.type, Rep).join(m.Site)
         .join(Rep, Rep.id == newest, isouter=cause is None))
    if cause is not None:
        q = q.where(Rep.cause == cause)
    if site is not None:
        q = q.where(m.Site.name == site)
    if machine_type is not None:
        q = q.where(m.Machine.type == machine_type)
    rows = session.execute(q.order_by(m.Site.name, m.Machine.name)).all()
    outs = iter(_diagnosis_out(session, [r[4] for r in rows if r[4] is not None]))
    return [MachineDiagnosis(machine_id=mid, site=site_, machine=name, type=type_,
                             last=next(outs) if rep is not None else None)
            for mid, site_, name, type_, rep in rows]
