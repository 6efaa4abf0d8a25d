"""The `diagnosis` rule kind through the ISA-18.2 lifecycle, on both databases: a named cause
raises an advisory naming it, ack/shelve work on it, `none` clears it, `unexplained` holds it,
and the per-window engine never evaluates it."""
from __future__ import annotations

from datetime import UTC, datetime, timedelta

from sqlalchemy import select

from schemas.alarms import AlarmRuleIn, RuleKind, RuleSpec
from service.alarms import acknowledge, evaluate, list_alarms, shelve
from service.alarms import store as alarm_store
from service.alarms.diagnosis import DEFAULT_RULE, ensure_default_rule
from service.jobs.alarm import raise_or_clear
from service.store import models as m
from service.store.writes import save_windows
from tests.helpers.store import window

NOW = datetime(2027, 1, 15, 8, 0, tzinfo=UTC)


def _setup(Session):
    with Session() as s:
        save_windows(s, [window(1, machine="m1", point="p1")])
        assert ensure_default_rule(s) is not None
        assert ensure_default_rule(s) is None  # once
        s.commit()
        mid = s.scalar(select(m.Machine.id))
        pid = s.scalar(select(m.Point.id))
    return mid, pid


def _verdict(Session, mid, pid, cause, gain, run_id=None, t=NOW):
    with Session() as s:
        ev = raise_or_clear(s, machine_id=mid, point_id=pid, run_id=run_id or 1, cause=cause, gain=gain,
                            names=("s1", "m1", "p1"), run_label="startup r1", now=t)
        s.commit()
    return ev


def test_named_cause_raises_an_advisory_naming_it_and_none_clears_it(Session):
    mid, pid = _setup(Session)
    assert _verdict(Session, mid, pid, "none", 0.02) == []  # healthy: no alarm
    assert _verdict(Session, mid, pid, "rub", 0.11) == []  # named, but within the default rule's margin (0.15)
    ev = _verdict(Session, mid, pid, "preload", 0.74)
    assert [(e.event, e.to_state.value, e.level.value, e.class_name, e.kind) for e in ev] == \
        [("activate", "unack", "alert", "preload", RuleKind.diagnosis)]
    assert "names preload" in ev[0].message and ev[0].rule_name == DEFAULT_RULE
    with Session() as s:
        (a,) = list_alarms(s, active_only=True)
        assert (a.class_name, round(a.value, 2), a.channel) == ("preload", 0.74, "run")
        assert [e.event for e in acknowledge(s, a.id, user="op", now=NOW)] == ["ack"]
        s.commit()
    assert _verdict(Session, mid, pid, "unexplained", 0.5) == []  # holds
    assert _verdict(Session, mid, pid, "preload", 0.8) == []  # same level, still acknowledged: nothing new
    ev = _verdict(Session, mid, pid, "none", 0.01)
    assert [(e.event, e.to_state.value) for e in ev] == [("clear", "normal")]
    with Session() as s:
        assert list_alarms(s, active_only=True) == []


def test_another_named_cause_at_the_same_level_is_an_event(Session):
    mid, pid = _setup(Session)
    _verdict(Session, mid, pid, "preload", 0.74)
    ev = _verdict(Session, mid, pid, "looseness", 0.40, run_id=2)
    assert [(e.event, e.from_state.value, e.to_state.value, e.level.value, e.class_name) for e in ev] == \
        [("reclassify", "unack", "unack", "alert", "looseness")]
    assert ev[0].comment == "cause preload -> looseness" and "names looseness" in ev[0].message
    assert _verdict(Session, mid, pid, "unexplained", 0.3, run_id=3) == []  # holds, and keeps the cause
    assert _verdict(Session, mid, pid, "looseness", 0.45, run_id=4) == []  # the same cause again: nothing new
    with Session() as s:
        (a,) = list_alarms(s, active_only=True)
        assert (a.state.value, a.class_name) == ("unack", "looseness")
        kinds = [e.event for e in s.scalars(select(m.AlarmEvent).order_by(m.AlarmEvent.id))]
    assert kinds == ["activate", "reclassify"]


def test_a_cause_change_when_a_shelving_ends_is_still_an_event(Session):
    mid, pid = _setup(Session)
    _verdict(Session, mid, pid, "support_anisotropy", 0.2)
    with Session() as s:
        (a,) = list_alarms(s, active_only=True)
        shelve(s, a.id, user="op", now=NOW, duration_s=3600)
        s.commit()
    ev = _verdict(Session, mid, pid, "looseness", 0.3, t=NOW + timedelta(hours=2))
    assert [e.event for e in ev] == ["shelve_expired", "reclassify"]
    assert ev[1].comment == "cause support_anisotropy -> looseness"


def test_shelved_diagnosis_alarm_does_not_annunciate(Session):
    mid, pid = _setup(Session)
    _verdict(Session, mid, pid, "support_anisotropy", 0.2)
    with Session() as s:
        (a,) = list_alarms(s, active_only=True)
        shelve(s, a.id, user="op", now=NOW, duration_s=3600)
        s.commit()
    assert _verdict(Session, mid, pid, "none", 0.0, t=NOW + timedelta(minutes=1)) == []  # tracked, silent
    ev = _verdict(Session, mid, pid, "rub", 0.3, t=NOW + timedelta(hours=2))  # shelving over, then the new verdict
    assert [e.event for e in ev] == ["shelve_expired", "activate"]  # condition was 0 (none) at expiry
    with Session() as s:
        (a,) = list_alarms(s, active_only=True)
        assert (a.state.value, a.class_name) == ("unack", "rub")


def test_a_disabled_rule_raises_nothing_and_windows_never_evaluate_diagnosis_rules(Session):
    mid, pid = _setup(Session)
    with Session() as s:
        for r in alarm_store.list_rules(s):
            alarm_store.update_rule(s, r.id, AlarmRuleIn(name=r.name, enabled=False, spec=r.spec), now=NOW)
        alarm_store.create_rule(s, AlarmRuleIn(name="own", machine_id=mid, spec=RuleSpec(kind=RuleKind.diagnosis,
                                                                                          alert=0.5)))
        s.commit()
    assert _verdict(Session, mid, pid, "preload", 0.3) == []  # below the machine rule's setpoint 0.5
    assert len(_verdict(Session, mid, pid, "preload", 0.6)) == 1
    h, frames = window(2, machine="m1", point="p1")
    with Session() as s:
        save_windows(s, [(h, frames)])
        assert evaluate(s, frames, now=NOW) == []
        s.commit()
        assert s.scalar(select(m.Alarm.channel).where(m.Alarm.channel != "run")) is None
