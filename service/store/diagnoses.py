"""Diagnosis reports of runs, write side (table ``diagnosis_reports``, kind ``run``).

One report per diagnosed run: ``cause`` and ``gain`` as columns for fleet queries, ``body`` the
JSON ``polewatch diagnose --measured`` writes plus ``curves`` and ``job`` (the #16 contract). The
read side for the API is :mod:`service.store.runs`. None of these functions commits.
"""
from __future__ import annotations

from datetime import datetime

from sqlalchemy import select
from sqlalchemy.orm import Session

from service.store import models as m

KIND = "run"


def save_run_report(session: Session, *, machine_id: int, run_id: int, cause: str, gain: float, summary: str,
                    body: dict, now: datetime) -> int:
    """Insert the report of one diagnosed run; its id."""
    row = m.DiagnosisReport(machine_id=machine_id, run_id=run_id, kind=KIND, cause=cause, gain=float(gain),
                            summary=summary, body=body, created_at=now)
    session.add(row)
    session.flush()
    return row.id


def run_report(session: Session, run_id: int) -> m.DiagnosisReport | None:
    """The newest report of a run, or None."""
    return session.execute(select(m.DiagnosisReport).where(m.DiagnosisReport.run_id == run_id,
                                                           m.DiagnosisReport.kind == KIND)
                           .order_by(m.DiagnosisReport.id.desc()).limit(1)).scalar_one_or_none()


def healthy_runs(session: Session, machine_id: int, model_version: int, limit: int) -> list[tuple[int, dict]]:
    """(run id, calibration dict) of the first ``limit`` runs of the machine diagnosed ``none``
    against ``model_version`` without a baseline (the candidates of that version's baseline), by run start."""
    q = (select(m.DiagnosisReport.run_id, m.DiagnosisReport.body)
         .join(m.DiagnosisJob, m.DiagnosisJob.report_id == m.DiagnosisReport.id)
         .join(m.Run, m.Run.id == m.DiagnosisReport.run_id)
         .where(m.DiagnosisReport.machine_id == machine_id, m.DiagnosisReport.kind == KIND,
                m.DiagnosisReport.cause == "none", m.DiagnosisJob.model_version == model_version)
         .order_by(m.Run.t_start_ns, m.Run.id))
    out = []
    for run_id, body in session.execute(q):
        job = (body or {}).get("job") or {}
        if job.get("baseline"):  # diagnosed with the baseline already applied: not a baseline source
            continue
        out.append((run_id, (body or {}).get("calibration") or {}))
        if len(out) >= limit:
            break
    return out
