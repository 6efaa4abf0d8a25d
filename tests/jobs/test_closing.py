"""When a run is over (both databases): a newer window outside it closes it, a run still
receiving windows stays open, silence closes it after close_after_s; a closed run is queued once."""
from __future__ import annotations

from datetime import UTC, datetime

from sqlalchemy import select

from schemas.wire import TransientState
from service.jobs import closing
from service.store import machine_models as mm
from service.store import models as m
from service.store.writes import save_windows
from tests.helpers.store import DT, T0, window

NOW = datetime(2027, 1, 15, 9, 0, tzinfo=UTC)
UP = TransientState.startup


def _save(Session, items):
    with Session() as s:
        save_windows(s, items)
        s.commit()


def _bind_all(Session):
    with Session() as s:
        for mid in s.scalars(select(m.Machine.id)):
            mm.bind_model(s, mid, rig="seed-a", rig_toml=None, created_by="t", now=NOW)
        s.commit()


def test_a_newer_window_outside_the_run_closes_it_and_queues_it_once(Session):
    _save(Session, [window(i, machine="m1", state=UP, run_id="m1:startup:a") for i in range(3)] +
          [window(i, machine="m2", state=UP, run_id="m2:startup:a") for i in range(3)])
    _bind_all(Session)
    late = T0 + 10 * DT  # data time: "now" in wall-clock terms is far later only for the silence rule
    assert closing.close_runs(Session, now=NOW, now_ns=late) == []  # both still running
    _save(Session, [window(3, machine="m1")])  # m1 went steady: its run is over
    got = closing.close_runs(Session, now=NOW, now_ns=late)
    with Session() as s:
        r1 = s.scalar(select(m.Run.id).where(m.Run.run_key == "m1:startup:a"))
        assert [(c.run_id, c.queued) for c in got] == [(r1, True)]
        assert s.scalar(select(m.DiagnosisJob.run_id)) == r1
    assert closing.close_runs(Session, now=NOW, now_ns=late) == []
    # m2 fell silent: closed once its last window is older than close_after_s
    got = closing.close_runs(Session, now=NOW, now_ns=T0 + 3 * DT + 121 * 10**9, close_after_s=120)
    assert len(got) == 1 and got[0].queued
    with Session() as s:
        assert len(list(s.scalars(select(m.DiagnosisJob)))) == 2


def test_a_new_run_right_after_closes_the_previous_one(Session):
    _save(Session, [window(i, machine="m1", state=UP, run_id="m1:startup:a") for i in range(3)] +
          [window(i, machine="m1", state=TransientState.coastdown, run_id="m1:coastdown:b") for i in range(3, 5)])
    _bind_all(Session)
    got = closing.close_runs(Session, now=NOW, now_ns=T0 + 6 * DT)
    with Session() as s:
        first = s.scalar(select(m.Run.id).where(m.Run.run_key == "m1:startup:a"))
    assert [c.run_id for c in got] == [first]  # the coastdown is still going
