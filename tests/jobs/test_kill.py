"""Acceptance (#16): kill -9 a real `polewatch diagnoser` during a job; after a restart the job
completes once and the run has exactly one report (both databases)."""
from __future__ import annotations

import os
from datetime import UTC, datetime

from sqlalchemy import func, select

from service.store import machine_models as mm
from service.store import models as m
from tests.edge.procs import Proc
from tests.helpers.wait import wait_until
from tests.jobs.conftest import HEAVY_DBS
from tests.jobs.simruns import store_run

LEASE_S = 3.0


def _job(Session, run_id):
    with Session() as s:
        return s.scalar(select(m.DiagnosisJob).where(m.DiagnosisJob.run_id == run_id))


@HEAVY_DBS
def test_kill_9_during_a_job_then_restart_completes_it_once(tmp_path, db_url, Session):
    run_id = store_run(Session, "healthy", ramp_s=30.0)
    with Session() as s:
        mid = s.scalar(select(m.Run.machine_id).where(m.Run.id == run_id))
        mm.bind_model(s, mid, rig="seed-a", rig_toml=None, created_by="test", now=datetime.now(UTC))
        s.commit()
    args = ["diagnoser", "--db", db_url, "--no-zenoh", "--lease-s", str(LEASE_S), "--poll-s", "0.2", "--log-level", "info"]
    p = Proc("diagnoser", args, tmp_path)
    try:
        p.start()
        assert wait_until(lambda: (j := _job(Session, run_id)) is not None and j.state == "running", 120), p.logs()
        # a diagnosis is batch work below the workers' priority: `--nice` defaults to 10 (capped at 19)
        assert os.getpriority(os.PRIO_PROCESS, p.p.pid) == min(19, os.getpriority(os.PRIO_PROCESS, 0) + 10)
        p.kill()  # SIGKILL in the middle of the diagnosis: the job stays "running" under a dead lease
        dead = _job(Session, run_id)
        assert (dead.state, dead.attempts, dead.report_id) == ("running", 1, None)
        p.start()
        assert wait_until(lambda: _job(Session, run_id).state in ("done", "failed"), 300), p.logs()
    finally:
        p.stop()
    job = _job(Session, run_id)
    assert job.state == "done", (job.error, p.logs())
    assert job.attempts == 2 and job.lease_owner is None and job.report_id is not None
    with Session() as s:
        n = s.scalar(select(func.count()).select_from(m.DiagnosisReport).where(m.DiagnosisReport.run_id == run_id))
        assert n == 1  # diagnosed once: the killed attempt stored nothing
        assert s.scalar(select(func.count()).select_from(m.DiagnosisJob)) == \
            s.scalar(select(func.count()).select_from(m.Run).where(m.Run.closed.is_(True)))  # one job per closed run
