"""evaluate() and the operator actions through a real store, on SQLite and PostgreSQL."""
from __future__ import annotations

from datetime import UTC, datetime, timedelta

import numpy as np
import pytest

from schemas.alarms import AlarmRuleIn, AlarmState, Ellipse, RuleSpec
from schemas.classes import LearnClassesRequest, ReferenceClass
from schemas.wire import TransientState
from service import alarms
from service.alarms.lifecycle import TransitionError
from service.store import repository as repo
from tests.helpers.store import pole, window

NOW = datetime(2027, 1, 15, 9, 0, tzinfo=UTC)


class Rig:
    """Feeds windows of one machine through save_window + evaluate, one commit per window."""

    def __init__(self, session, machine="m1"):
        self.s, self.machine, self.seq = session, machine, 0
        repo.ensure_point(session, "s1", machine, "p1")
        session.commit()
        self.machine_id = repo.find_machine(session, "s1", machine)

    def rule(self, name: str, fleet: bool = False, **spec) -> int:
        r = alarms.create_rule(self.s, AlarmRuleIn(name=name, machine_id=None if fleet else self.machine_id,
                                                   spec=RuleSpec(**spec)))
        self.s.commit()
        return r.id

    def feed(self, zeta=0.05, f=44.0, state=TransientState.steady, quality=(), speed=3000.0):
        h, frames = window(self.seq, machine=self.machine, state=state, quality=quality, speed_rpm=speed,
                           poles={"x": [pole(1, f, zeta)]})
        assert repo.save_window(self.s, h, frames)
        events = alarms.evaluate(self.s, frames, now=NOW + timedelta(seconds=self.seq))
        self.s.commit()
        self.seq += 1
        return [(e.event, e.to_state.value) for e in events]

    def alarm(self):
        (a,) = alarms.list_alarms(self.s, machine_id=self.machine_id)
        return a


FLOOR = dict(kind="damping_floor", mode=1, alert=0.02, danger=0.01)


def test_floor_rule_full_cycle_with_audit_and_cursor(Session):
    with Session() as s:
        rig = Rig(s)
        rig.rule("floor", **FLOOR)
        assert rig.feed(0.05) == []
        assert rig.feed(0.015) == [("activate", "unack")]
        assert rig.feed(0.005) == [("escalate", "unack")]
        a = rig.alarm()
        assert (a.state, a.level.value, a.value, a.condition_active) == (AlarmState.unack, "danger", 0.005, True)
        (ack,) = alarms.acknowledge(s, a.id, user="alice", comment="calling maintenance", now=NOW + timedelta(minutes=1))
        s.commit()
        assert (ack.event, ack.to_state, ack.user, ack.comment) == ("ack", AlarmState.ack, "alice", "calling maintenance")
        assert alarms.acknowledge(s, a.id, user="alice", now=NOW) == []  # idempotent
        assert rig.feed(0.05) == [("clear", "normal")]
        events = alarms.list_events(s)
        assert [e.id for e in events] == sorted(e.id for e in events) and len({e.id for e in events}) == 4
        assert [e.event for e in alarms.list_events(s, after_id=events[1].id)] == ["ack", "clear"]
        assert alarms.active_alarms(s) == []
        assert rig.alarm().acked_by is None  # back to normal forgets the acknowledgement


def test_return_to_normal_unacknowledged_then_ack(Session):
    with Session() as s:
        rig = Rig(s)
        rig.rule("floor", **FLOOR)
        rig.feed(0.015)
        assert rig.feed(0.05) == [("clear", "rtn_unack")]
        assert [a.state for a in alarms.active_alarms(s)] == [AlarmState.rtn_unack]
        (e,) = alarms.acknowledge(s, rig.alarm().id, user="bob", now=NOW)
        assert e.to_state is AlarmState.normal


def test_latching_rule_waits_for_reset(Session):
    with Session() as s:
        rig = Rig(s)
        rig.rule("floor", latching=True, **FLOOR)
        rig.feed(0.015)
        assert rig.feed(0.05) == [("clear", "latched")]
        assert rig.feed(0.05) == []
        (e,) = alarms.acknowledge(s, rig.alarm().id, user="bob", now=NOW)
        assert (e.event, e.to_state) == ("reset", AlarmState.normal)


def test_timed_shelving_hides_and_expires(Session):
    with Session() as s:
        rig = Rig(s)
        rig.rule("floor", **FLOOR)
        aid = rig.alarm_id = None
        rig.feed(0.05)
        aid = rig.alarm().id
        (e,) = alarms.shelve(s, aid, user="op", duration_s=30, comment="known, planned outage", now=NOW)
        s.commit()
        assert (e.to_state, e.comment) == (AlarmState.shelved, "known, planned outage")
        assert rig.feed(0.005) == []  # in alarm, but shelved: nothing annunciates
        assert rig.alarm().condition_active
        assert alarms.expire_shelves(s, now=NOW + timedelta(seconds=10)) == []
        (x,) = alarms.expire_shelves(s, now=NOW + timedelta(seconds=30))
        s.commit()
        assert (x.event, x.to_state, x.level.value) == ("shelve_expired", AlarmState.unack, "danger")
        with pytest.raises(ValueError, match="exactly one"):
            alarms.shelve(s, aid, user="op", now=NOW)


def test_unshelve_by_operator(Session):
    with Session() as s:
        rig = Rig(s)
        rig.rule("floor", **FLOOR)
        rig.feed(0.05)
        aid = rig.alarm().id
        alarms.shelve(s, aid, user="op", until=NOW + timedelta(hours=8), now=NOW)
        (e,) = alarms.unshelve(s, aid, user="op", now=NOW + timedelta(minutes=5))
        assert e.to_state is AlarmState.normal
        with pytest.raises(TransitionError, match="not shelved"):
            alarms.unshelve(s, aid, user="op", now=NOW)


def test_suppression_during_transients(Session):
    with Session() as s:
        rig = Rig(s)
        rig.rule("floor", suppress_in_transient=True, **FLOOR)
        assert rig.feed(0.005, state=TransientState.startup) == [("suppress", "suppressed")]
        assert rig.feed(0.005, state=TransientState.startup) == []
        assert rig.feed(0.005, state=TransientState.steady) == [("unsuppress", "normal"), ("activate", "unack")]


def test_out_of_service_and_back(Session):
    with Session() as s:
        rig = Rig(s)
        rig.rule("floor", **FLOOR)
        rig.feed(0.015)
        aid = rig.alarm().id
        (e,) = alarms.set_in_service(s, aid, False, user="eng", comment="probe replaced", now=NOW)
        assert (e.event, e.to_state) == ("remove", AlarmState.out_of_service)
        assert rig.feed(0.005) == []
        (e,) = alarms.set_in_service(s, aid, True, user="eng", now=NOW)
        assert e.to_state is AlarmState.normal
        assert rig.feed(0.005) == [("activate", "unack")]  # re-evaluated from scratch


def test_not_ok_windows_do_not_alarm(Session):
    with Session() as s:
        rig = Rig(s)
        rig.rule("floor", **FLOOR)
        assert rig.feed(0.005, quality=["flatline"]) == []
        assert rig.feed(0.005, quality=["replayed"]) == [("activate", "unack")]  # informational flag


def test_on_delay_uses_data_time(Session):
    with Session() as s:
        rig = Rig(s)
        rig.rule("region", kind="region", mode=1, region=Ellipse(center=(44.0, 0.05), axes=(1.0, 0.02)), on_delay_s=2)
        assert [rig.feed(f=46.0) for _ in range(3)] == [[], [], [("activate", "unack")]]


def test_fleet_wide_rule_reaches_every_machine_and_disabled_rules_do_not(Session):
    with Session() as s:
        a, b = Rig(s, "m1"), Rig(s, "m2")
        a.rule("fleet floor", fleet=True, **FLOOR)
        off = b.rule("off", **FLOOR)
        rule = alarms.get_rule(s, off)
        alarms.update_rule(s, off, AlarmRuleIn(name="off", machine_id=b.machine_id, enabled=False, spec=rule.spec), now=NOW)
        s.commit()
        assert a.feed(0.015) == [("activate", "unack")]
        assert b.feed(0.015) == [("activate", "unack")]
        assert {x.rule_name for x in alarms.list_alarms(s)} == {"fleet floor"}
        assert [r.name for r in alarms.list_rules(s, machine_id=b.machine_id)] == ["fleet floor", "off"]
        assert [r.name for r in alarms.list_rules(s, machine_id=b.machine_id, enabled=True)] == ["fleet floor"]
        assert alarms.delete_rule(s, off) and not alarms.delete_rule(s, off)
        with pytest.raises(LookupError):
            alarms.create_rule(s, AlarmRuleIn(name="x", machine_id=999, spec=RuleSpec(**FLOOR)))


def test_classes_learned_from_history_drive_a_distance_rule(Session):
    rng = np.random.default_rng(5)
    with Session() as s:
        rig = Rig(s)
        for f, z in rng.multivariate_normal([44.0, 0.05], [[0.04, 0], [0, 1e-5]], size=60):
            rig.feed(zeta=float(z), f=float(f))
        healthy, = alarms.learn_from_store(s, LearnClassesRequest(machine_id=rig.machine_id, mode=1, names=["healthy"]))
        assert healthy.n == 60 and np.allclose(healthy.mean, [44.0, 0.05], atol=[0.1, 0.002])
        alarms.save_classes(s, [ReferenceClass(name="rub", features=["f_hz", "zeta"], mean=[47.0, 0.03],
                                               cov=[[0.04, 0], [0, 1e-5]], n=30, source="sim:rub")])
        s.commit()
        assert {c.name for c in alarms.list_classes(s, machine_id=rig.machine_id)} == {"healthy", "rub"}
        rig.rule("dist", kind="distance", mode=1, class_name="healthy", candidates=["healthy", "rub"], alert=4.0)
        assert rig.feed(zeta=0.05, f=44.05) == []
        assert rig.feed(zeta=0.031, f=46.9) == [("activate", "unack")]
        a = rig.alarm()
        assert a.class_name == "rub" and a.value > 4.0
        (e,) = [e for e in alarms.list_events(s) if e.event == "activate"]
        assert "nearest class rub" in e.message


def test_missing_class_skips_the_rule_without_stopping_others(Session):
    with Session() as s:
        rig = Rig(s)
        rig.rule("dist", kind="distance", mode=1, class_name="nope", alert=3.0)
        rig.rule("floor", **FLOOR)
        assert rig.feed(0.015) == [("activate", "unack")]


def test_a_corrupt_stored_rule_is_skipped(Session):
    from service.store import models as m

    with Session() as s:
        rig = Rig(s)
        rig.rule("floor", **FLOOR)
        s.add(m.AlarmRule(machine_id=rig.machine_id, name="broken", kind="region", spec={"kind": "region"}))
        s.commit()
        assert rig.feed(0.015) == [("activate", "unack")]
