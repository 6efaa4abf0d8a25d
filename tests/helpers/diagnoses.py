"""Seed runs, diagnosis jobs and reports straight through the models (issue #16 read-side tests).

The real writers (the worker's run tracking, ``service.jobs``, ``service.store.diagnoses``) are
exercised by their own tests and by tests/e2e/test_diagnosis_e2e.py; the read side is tested here
against rows whose content the test knows exactly.
"""
from __future__ import annotations

from datetime import UTC, datetime, timedelta

from service.store import models as m
from service.store.writes import ensure_point

T0 = 1_800_000_000_000_000_000  # 2027-01-15T08:00:00Z [ns]
NOW = datetime(2027, 1, 15, 9, 0, tzinfo=UTC)


def seed_run(s, site: str, machine: str, run_key: str, *, t_start_ns: int, duration_s: float = 40.0,
             state: str = "startup", rpm: tuple[float, float] = (300.0, 3600.0), closed: bool = True,
             archived: int = 0, point: str = "de") -> m.Run:
    """A run row (and ``archived`` windows with archived samples, 1 s apart); flushed, not committed."""
    _, machine_id, point_id = ensure_point(s, site, machine, point)
    run = m.Run(machine_id=machine_id, run_key=run_key, state=state, t_start_ns=t_start_ns,
                t_end_ns=t_start_ns + int(duration_s * 1e9), rpm_min=rpm[0], rpm_max=rpm[1], closed=closed)
    s.add(run)
    s.flush()
    for i in range(archived):
        t0 = t_start_ns + i * 1_000_000_000
        w = m.Window(point_id=point_id, seq=t0 // 1_000_000_000, epoch=0, t0_ns=t0, t1_ns=t0 + 1_000_000_000,
                     speed_rpm=rpm[0], state=state, quality=[], ok=True, run_id=run.id)
        s.add(w)
        s.flush()
        s.add(m.WindowSamples(window_id=w.id, machine_id=machine_id, point_id=point_id, run_id=run.id,
                              kind="transient", t0_ns=t0, fs=512.0, n=4, channels=["x"], units=["m"],
                              codec="raw-f32", raw_bytes=16, data=b"\0" * 16))
    s.flush()
    return run


def seed_job(s, run: m.Run, state: str, *, attempts: int = 1, error: str | None = None,
             report: m.DiagnosisReport | None = None, finished_at: datetime | None = None) -> m.DiagnosisJob:
    job = m.DiagnosisJob(run_id=run.id, machine_id=run.machine_id, state=state, attempts=attempts, error=error,
                         created_at=NOW, started_at=NOW if state != "queued" else None,
                         finished_at=finished_at or (NOW + timedelta(minutes=1) if state in ("done", "failed") else None),
                         report_id=report.id if report is not None else None, model_version=1)
    s.add(job)
    s.flush()
    return job


def seed_report(s, run: m.Run, cause: str, gain: float, *, created_at: datetime | None = None,
                body: dict | None = None, summary: str | None = None) -> m.DiagnosisReport:
    """A ``kind="run"`` report shaped as ``polewatch diagnose`` writes it, plus curves and job."""
    body = body if body is not None else {
        "cause": cause, "gain": gain, "explanation": f"{cause} explains the held-out bands",
        "residuals_nominal": {"amp_1x": 0.4}, "calibration": {"k_scale": 1.02}, "candidates": [],
        "info": {"bands": 12},
        "curves": {"speed_rpm": [600.0, 1200.0], "measured": {"amp_1x_m": [1e-6, None]},
                   "model": {"amp_1x_m": [1.1e-6, 2e-6]}, "candidate": None},
        "job": {"run_id": run.id, "model_version": 1, "reference_run_id": None},
    }
    rep = m.DiagnosisReport(machine_id=run.machine_id, run_id=run.id, kind="run", cause=cause, gain=gain,
                            summary=summary or f"{cause} (gain {gain:.2f})", body=body,
                            created_at=created_at or NOW)
    s.add(rep)
    s.flush()
    return rep


def diagnosed(s, run: m.Run, cause: str, gain: float, **kw) -> m.DiagnosisReport:
    """A done job with its report (what a finished diagnosis leaves)."""
    rep = seed_report(s, run, cause, gain, **kw)
    seed_job(s, run, "done", report=rep)
    return rep
