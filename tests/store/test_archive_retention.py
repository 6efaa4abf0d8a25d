"""Retention of the transient archive: age and size cap, oldest first, whole runs; never the samples
of a run with a queued or running diagnosis, nor of a run not closed yet. A soak of many runs on
SQLite and PostgreSQL holds the cap round after round."""
from __future__ import annotations

from datetime import UTC, datetime

import numpy as np
import pytest
from sqlalchemy import func, select, update

from schemas.wire import TransientState, WindowHeader
from service.store import models as m
from service.store.archive import STEADY, ArchiveItem, save_samples
from service.store.retention import archive_stats, prune
from service.store.writes import save_windows

T0 = 1_800_000_000_000_000_000  # 2027-01-15T08:00:00Z [ns]
N, FS = 256, 256.0
RNG = np.random.default_rng(3)
NOISE = RNG.standard_normal((2, N)).astype("<f4")  # incompressible: every row about the same size


class Plant:
    """Writes runs (and steady windows) of one machine, one second per window, in time order."""

    def __init__(self, Session) -> None:
        self.Session, self.seq, self.t = Session, 0, T0
        self.runs: list[str] = []

    def _headers(self, k: int, run: str | None) -> list[WindowHeader]:
        hs = []
        for _ in range(k):
            hs.append(WindowHeader(site="s1", machine="m1", point="p1", seq=self.seq, t0_ns=self.t, fs=FS, n=N,
                                   channels=["x", "y"], units=["m", "m"], speed_rpm=900.0,
                                   state=TransientState.startup if run else TransientState.steady, run_id=run))
            self.seq, self.t = self.seq + 1, self.t + 10**9
        return hs

    def add(self, k: int, run: str | None, closed: bool = True, job: str | None = None) -> None:
        hs = self._headers(k, run)
        with self.Session() as s:
            save_windows(s, [(h, []) for h in hs])
            save_samples(s, [ArchiveItem(h, NOISE, kind=STEADY if run is None else "transient") for h in hs])
            if run is not None:
                rid = s.scalar(select(m.Run.id).where(m.Run.run_key == run))
                s.execute(update(m.Run).where(m.Run.id == rid).values(closed=closed))
                if job is not None:
                    s.add(m.DiagnosisJob(run_id=rid, machine_id=s.scalar(select(m.Run.machine_id).where(m.Run.id == rid)),
                                         state=job))
                self.runs.append(run)
            s.commit()


def _held(Session) -> dict[str | None, int]:
    """{run key (None: outside runs): archived windows}."""
    with Session() as s:
        rows = s.execute(select(m.Run.run_key, func.count(m.WindowSamples.id))
                         .select_from(m.WindowSamples).outerjoin(m.Run, m.Run.id == m.WindowSamples.run_id)
                         .group_by(m.Run.run_key)).all()
    return {k: n for k, n in rows}


def _size(Session) -> int:
    with Session() as s:
        return archive_stats(s).stored_bytes


def test_prune_by_age_keeps_the_young_and_the_protected(Session):
    p = Plant(Session)
    p.add(5, "old-done", job="done")
    p.add(5, "old-queued", job="queued")
    p.add(5, "old-running", job="running")
    p.add(5, "old-open", closed=False)
    p.add(3, None)
    p.add(5, "young-done", job="done")
    now = datetime.fromtimestamp((T0 + 26 * 10**9) / 1e9, UTC)  # cutoff at 23 s: the young run starts there
    with Session() as s:
        # keep 3 s: windows 0..22 s are older; runs go whole (young-done: 23..27 s stays)
        res = prune(s, keep_days=3 / 86400, now=now)
        s.commit()
    held = _held(Session)
    assert held == {"old-queued": 5, "old-running": 5, "old-open": 5, "young-done": 5}
    assert res.deleted_rows == 8 and res.deleted_runs == 1 and res.cap_met


def test_prune_to_a_cap_deletes_oldest_first(Session):
    p = Plant(Session)
    for i in range(6):
        p.add(4, f"r{i}", job="done" if i % 2 else None)
    one_run = _size(Session) // 6
    with Session() as s:
        res = prune(s, max_bytes=int(3.5 * one_run))
        s.commit()
    assert set(_held(Session)) == {"r3", "r4", "r5"}
    assert res.cap_met and res.kept_bytes <= 3.5 * one_run and res.deleted_runs == 3


def test_a_cap_below_the_protected_samples_is_reported_not_forced(Session):
    p = Plant(Session)
    p.add(4, "queued", job="queued")
    p.add(4, "open", closed=False)
    p.add(4, "done", job="done")
    with Session() as s:
        res = prune(s, max_bytes=0)
        s.commit()
    assert set(_held(Session)) == {"queued", "open"}
    assert not res.cap_met and res.kept_bytes == res.protected_bytes > 0


def test_bad_limits_are_refused():
    with pytest.raises(ValueError, match="keep_days"):
        prune(None, keep_days=-1)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="max_bytes"):
        prune(None, max_bytes=-5)  # type: ignore[arg-type]


def test_soak_many_runs_the_cap_holds_and_protected_runs_survive(Session):
    rng = np.random.default_rng(11)
    p = Plant(Session)
    p.add(2, "first-run")
    cap = None
    protected: set[str] = set()
    for rnd in range(12):
        for j in range(5):
            state = rng.choice(["done", "failed", "none", "queued", "running", "open"], p=[.4, .1, .2, .1, .1, .1])
            run = f"r{rnd}-{j}"
            p.add(int(rng.integers(2, 6)), run, closed=state != "open",
                  job=None if state in ("none", "open") else str(state))
            if state in ("queued", "running", "open"):
                protected.add(run)
        p.add(int(rng.integers(0, 4)), None)  # steady windows between the runs
        if cap is None:
            cap = int(_size(Session) * 1.5)  # about three rounds' worth
        with Session() as s:
            res = prune(s, max_bytes=cap)
            s.commit()
        held = _held(Session)
        assert protected <= set(held), sorted(protected - set(held))  # never a protected run
        assert res.cap_met == (res.protected_bytes <= cap)
        if res.protected_bytes <= cap:
            assert _size(Session) <= cap
        # oldest first: what is gone is older than every unprotected run still held
        gone = [r for r in p.runs if r not in held and r not in protected]
        kept = [r for r in p.runs if r in held and r not in protected]
        if gone and kept:
            assert max(p.runs.index(r) for r in gone) < min(p.runs.index(r) for r in kept)
        # a done run's job later queued again (a re-diagnosis) is protected from then on
        if rnd == 6 and kept:
            with Session() as s:
                rid = s.scalar(select(m.Run.id).where(m.Run.run_key == kept[0]))
                s.execute(update(m.DiagnosisJob).where(m.DiagnosisJob.run_id == rid).values(state="queued"))
                if s.scalar(select(func.count()).select_from(m.DiagnosisJob).where(m.DiagnosisJob.run_id == rid)) == 0:
                    mid = s.scalar(select(m.Run.machine_id).where(m.Run.id == rid))
                    s.add(m.DiagnosisJob(run_id=rid, machine_id=mid, state="queued"))
                s.commit()
            protected.add(kept[0])
    assert len(p.runs) == 61 and len(_held(Session)) < 61  # the cap did delete
