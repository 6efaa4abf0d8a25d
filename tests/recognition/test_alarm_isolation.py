"""Trained classes as the alarm engine's reference classes: a held-out record's fault is isolated
by name through a distance rule, in a real store (SQLite), via service.alarms.evaluate."""
from __future__ import annotations

from datetime import UTC, datetime, timedelta

import pytest

from schemas.alarms import AlarmRuleIn, RuleSpec
from schemas.poles import PoleFrame
from schemas.wire import TransientState, WindowHeader
from service import alarms
from service.recognition.classifier import spec_of
from service.recognition.evaluate import cwru_split
from service.recognition.features import record_features
from service.recognition.pipeline import train
from service.store import repository as repo
from service.store.db import init_db, make_engine, session_factory

NOW = datetime(2027, 1, 15, 9, 0, tzinfo=UTC)
T0 = 1_800_000_000_000_000_000


@pytest.fixture
def Session(tmp_path):
    eng = make_engine(f"sqlite:///{tmp_path / 'store.db'}")
    init_db(eng)
    yield session_factory(eng)
    eng.dispose()


def _frames(wf, rec, seq0: int, n: int):
    """One (seq, header, [frame]) per window: the slot poles as the frame's modes."""
    for i, poles in enumerate(wf.poles):
        seq = seq0 + i
        t0 = T0 + seq * 10**9
        h = WindowHeader(site="lab", machine="cwru", point="de", seq=seq, t0_ns=t0, fs=rec.fs, n=n, channels=["de"],
                         units=["g"], speed_rpm=rec.shaft_hz * 60.0, state=TransientState.steady)
        f = PoleFrame(site="lab", machine="cwru", point="de", channel="de", seq=seq, t0_ns=t0, t1_ns=t0 + 10**9,
                      speed_rpm=rec.shaft_hz * 60.0, state=TransientState.steady, order=12, poles=list(poles.values()))
        yield seq, h, [f]


@pytest.fixture(scope="module")
def load0_classes(cwru_records):
    return train(cwru_split(cwru_records, 0), "cwru", max_windows=20)[0]


@pytest.mark.parametrize("held_out", ["IR021_1", "B007_1", "OR021at6_1"])
def test_alarm_engine_isolates_held_out_fault_by_name(Session, cwru_records, load0_classes, held_out):
    classes = load0_classes
    spec = spec_of(classes)
    rec = next(r for r in cwru_records if r.name == held_out)
    normal = next(r for r in cwru_split(cwru_records, 1) if r.label == "normal")
    with Session() as s:
        repo.ensure_point(s, "lab", "cwru", "de")
        s.commit()
        machine_id = repo.find_machine(s, "lab", "cwru")
        alarms.save_classes(s, classes, machine_id=machine_id)
        names = [c.name for c in classes]
        alarms.create_rule(s, AlarmRuleIn(name="fault isolation", machine_id=machine_id, spec=RuleSpec(
            kind="distance", mode=0, class_name="normal", candidates=names, alert=6.0)))
        s.commit()
        seq = 0
        # held-out normal windows first: no alarm
        for seq, h, frames in _frames(record_features(normal, spec, 5), normal, 0, spec.window):
            assert repo.save_window(s, h, frames)
            assert alarms.evaluate(s, frames, now=NOW + timedelta(seconds=seq)) == []
            s.commit()
        events = []
        first = seq + 1  # the faulty record's windows follow the normal ones
        for seq, h, frames in _frames(record_features(rec, spec, 5), rec, first, spec.window):
            assert repo.save_window(s, h, frames)
            events += alarms.evaluate(s, frames, now=NOW + timedelta(seconds=seq))
            s.commit()
        assert [e.event for e in events][:1] == ["activate"]
        (a,) = alarms.list_alarms(s, machine_id=machine_id)
        assert a.class_name == rec.label and a.value > 6.0
        assert f"nearest class {rec.label}" in events[0].message

