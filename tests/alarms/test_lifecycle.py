"""ISA-18.2 lifecycle: every transition of the state machine, and the refused ones."""
from __future__ import annotations

from dataclasses import replace
from datetime import UTC, datetime, timedelta

import pytest

from schemas.alarms import AlarmState as S
from service.alarms.lifecycle import AlarmStatus, Event, TransitionError, transition

NOW = datetime(2027, 1, 15, 8, 0, tzinfo=UTC)
LATER = NOW + timedelta(hours=1)


def st(state: S, level: int = 0, condition: int | None = None, **kw) -> AlarmStatus:
    cond = level if condition is None else condition
    return AlarmStatus(state=state, level=level, condition=cond, **kw)


def cond(level: int) -> Event:
    return Event("condition", level=level)


ACK = Event("ack", user="op1", comment="seen it")

# (start status, event, expected state, expected level, expected audit event name or None)
CASES = [
    ("normal -> unack on activation", st(S.normal), cond(1), S.unack, 1, "activate"),
    ("normal -> unack at danger", st(S.normal), cond(2), S.unack, 2, "activate"),
    ("normal stays on clear", st(S.normal), cond(0), S.normal, 0, None),
    ("unack -> ack", st(S.unack, 1), ACK, S.ack, 1, "ack"),
    ("unack -> rtn_unack on clear", st(S.unack, 1), cond(0), S.rtn_unack, 1, "clear"),
    ("unack -> latched on clear (latching)", st(S.unack, 1, latching=True), cond(0), S.latched, 1, "clear"),
    ("unack escalates", st(S.unack, 1), cond(2), S.unack, 2, "escalate"),
    ("unack deescalates", st(S.unack, 2), cond(1), S.unack, 1, "deescalate"),
    ("unack same level: nothing", st(S.unack, 1), cond(1), S.unack, 1, None),
    ("ack -> normal on clear", st(S.ack, 1), cond(0), S.normal, 0, "clear"),
    ("ack -> latched on clear (latching)", st(S.ack, 1, latching=True), cond(0), S.latched, 1, "clear"),
    ("ack -> unack on escalation", st(S.ack, 1), cond(2), S.unack, 2, "escalate"),
    ("ack deescalates quietly", st(S.ack, 2), cond(1), S.ack, 1, "deescalate"),
    ("ack again: idempotent", st(S.ack, 1), ACK, S.ack, 1, None),
    ("rtn_unack -> normal on ack", st(S.rtn_unack, 1, 0), ACK, S.normal, 0, "ack"),
    ("rtn_unack -> unack on return", st(S.rtn_unack, 1, 0), cond(1), S.unack, 1, "activate"),
    ("latched -> normal on reset (ack)", st(S.latched, 1, 0, latching=True), ACK, S.normal, 0, "reset"),
    ("latched -> unack on return", st(S.latched, 1, 0, latching=True), cond(2), S.unack, 2, "activate"),
    ("latched ignores clear", st(S.latched, 1, 0, latching=True), cond(0), S.latched, 1, None),
    ("normal ack: no-op", st(S.normal), ACK, S.normal, 0, None),
    ("normal -> shelved", st(S.normal), Event("shelve", user="op", until=LATER), S.shelved, 0, "shelve"),
    ("unack -> shelved", st(S.unack, 1), Event("shelve", user="op", until=LATER), S.shelved, 1, "shelve"),
    ("ack -> shelved", st(S.ack, 1), Event("shelve", user="op", until=LATER), S.shelved, 1, "shelve"),
    ("rtn_unack -> shelved", st(S.rtn_unack, 1, 0), Event("shelve", user="op", until=LATER), S.shelved, 1, "shelve"),
    ("latched -> shelved", st(S.latched, 1, 0), Event("shelve", user="op", until=LATER), S.shelved, 1, "shelve"),
    ("shelved -> re-shelved", st(S.shelved, 0, shelved_until=LATER), Event("shelve", user="op", until=LATER + timedelta(1)),
     S.shelved, 0, "shelve"),
    ("shelved tracks the condition silently", st(S.shelved, 0, shelved_until=LATER), cond(2), S.shelved, 0, None),
    ("shelved -> normal on unshelve", st(S.shelved, 0, 0, shelved_until=LATER), Event("unshelve", user="op"),
     S.normal, 0, "unshelve"),
    ("shelved -> unack on unshelve while in alarm", st(S.shelved, 0, 2, shelved_until=LATER),
     Event("unshelve", user="op"), S.unack, 2, "unshelve"),
    ("shelved stays before expiry", st(S.shelved, 0, 1, shelved_until=LATER), Event("tick"), S.shelved, 0, None),
    ("normal -> suppressed", st(S.normal), Event("suppress"), S.suppressed, 0, "suppress"),
    ("unack -> suppressed", st(S.unack, 1), Event("suppress"), S.suppressed, 0, "suppress"),
    ("ack -> suppressed", st(S.ack, 2), Event("suppress"), S.suppressed, 0, "suppress"),
    ("suppressed ignores the condition", st(S.suppressed), cond(2), S.suppressed, 0, None),
    ("suppressed -> normal", st(S.suppressed), Event("unsuppress"), S.normal, 0, "unsuppress"),
    ("shelved is not suppressed", st(S.shelved, 0, shelved_until=LATER), Event("suppress"), S.shelved, 0, None),
    ("unack -> out of service", st(S.unack, 1), Event("remove", user="eng"), S.out_of_service, 0, "remove"),
    ("shelved -> out of service", st(S.shelved, 1, shelved_until=LATER), Event("remove", user="eng"),
     S.out_of_service, 0, "remove"),
    ("suppressed -> out of service", st(S.suppressed), Event("remove", user="eng"), S.out_of_service, 0, "remove"),
    ("out of service ignores the condition", st(S.out_of_service), cond(2), S.out_of_service, 0, None),
    ("out of service -> normal on restore", st(S.out_of_service, 0, 2), Event("restore", user="eng"), S.normal, 0,
     "restore"),
]


@pytest.mark.parametrize("name,start,event,state,level,audit", CASES, ids=[c[0] for c in CASES])
def test_transition(name, start, event, state, level, audit):
    new, audits = transition(start, event, NOW)
    assert (new.state, new.level) == (state, level)
    if audit is None:
        assert audits == []
    else:
        (a,) = audits
        assert (a.event, a.from_state, a.to_state, a.t) == (audit, start.state, state, NOW)
        assert (a.user, a.comment) == (event.user, event.comment)


def test_timed_shelving_expires_into_the_current_condition():
    shelved = st(S.shelved, 0, 0, shelved_until=LATER)
    new, (a,) = transition(shelved, Event("tick"), LATER)
    assert (new.state, a.event, new.shelved_until) == (S.normal, "shelve_expired", None)
    in_alarm = replace(shelved, condition=1)
    new, _ = transition(in_alarm, Event("tick"), LATER + timedelta(seconds=1))
    assert (new.state, new.level, new.active_since) == (S.unack, 1, LATER + timedelta(seconds=1))


def test_acknowledgement_records_user_and_time():
    new, (a,) = transition(st(S.unack, 1), ACK, NOW)
    assert (new.acked_by, new.acked_at) == ("op1", NOW)
    # escalation re-annunciates and forgets the old acknowledgement
    esc, _ = transition(new, cond(2), LATER)
    assert (esc.state, esc.acked_by, esc.acked_at) == (S.unack, None, None)


def test_activation_stamps_active_since_and_normal_clears_it():
    a, _ = transition(st(S.normal), cond(1), NOW)
    assert a.active_since == NOW
    b, _ = transition(a, ACK, NOW)
    c, _ = transition(b, cond(0), LATER)
    assert (c.state, c.active_since, c.acked_by) == (S.normal, None, None)


def test_restore_and_unsuppress_reset_the_condition_for_reevaluation():
    restored, _ = transition(st(S.out_of_service, 0, 2), Event("restore", user="eng"), NOW)
    assert restored.condition == 0
    unsup, _ = transition(st(S.suppressed, 0, 1), Event("unsuppress"), NOW)
    assert unsup.condition == 0
    again, (a,) = transition(restored, cond(2), NOW)
    assert (again.state, a.event) == (S.unack, "activate")


@pytest.mark.parametrize("start,event,match", [
    (st(S.normal), Event("ack"), "user"),
    (st(S.normal), Event("shelve", user="op"), "end time"),
    (st(S.normal), Event("shelve", user="op", until=NOW - timedelta(seconds=1)), "end time"),
    (st(S.normal), Event("shelve", until=LATER), "user"),
    (st(S.out_of_service), Event("shelve", user="op", until=LATER), "out_of_service"),
    (st(S.suppressed), Event("shelve", user="op", until=LATER), "suppressed"),
    (st(S.normal), Event("unshelve", user="op"), "not shelved"),
    (st(S.normal), Event("restore", user="op"), "not out of service"),
])
def test_refused_actions_name_the_problem(start, event, match):
    with pytest.raises(TransitionError, match=match):
        transition(start, event, NOW)


def test_bad_condition_level_is_refused():
    with pytest.raises(ValueError, match="0, 1 or 2"):
        transition(st(S.normal), cond(3), NOW)
