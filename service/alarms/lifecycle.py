"""ISA-18.2 alarm lifecycle as a pure state machine: ``transition(status, event, now)``.

States (schemas.alarms.AlarmState) and what moves them:

    normal      --condition>0-->       unack                     (activate)
    unack       --ack-->               ack
    unack       --condition=0-->       rtn_unack | latched       (clear; latched if the rule latches)
    unack       --level change-->      unack, new level          (escalate / deescalate)
    ack         --condition=0-->       normal | latched
    ack         --higher level-->      unack                     (escalate: re-annunciates)
    ack         --lower level>0-->     ack, new level            (deescalate)
    rtn_unack   --ack-->               normal
    rtn_unack   --condition>0-->       unack
    latched     --ack (reset)-->       normal
    latched     --condition>0-->       unack
    any but out_of_service --shelve(until)--> shelved            (re-shelving moves ``until``)
    shelved     --unshelve | now >= until--> unack if the condition holds, else normal
    normal/unack/ack/rtn_unack/latched --suppress--> suppressed  (transient, by design)
    suppressed  --unsuppress-->        normal                    (the rule is re-evaluated)
    any         --remove-->            out_of_service
    out_of_service --restore-->        normal

While shelved, suppressed or out of service the condition is tracked but nothing annunciates.
Acknowledging an alarm that needs no acknowledgement is a no-op (idempotent for SCADA), not an error.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from datetime import datetime
from typing import Literal

from schemas.alarms import AlarmState as S

EventKind = Literal["condition", "ack", "shelve", "unshelve", "tick", "suppress", "unsuppress", "remove", "restore"]


class TransitionError(ValueError):
    """An operator action that the current state does not allow; the message says why."""


@dataclass(frozen=True)
class AlarmStatus:
    state: S = S.normal
    level: int = 0  # annunciated level: 0 none, 1 alert, 2 danger
    condition: int = 0  # debounced condition level, tracked in every state
    latching: bool = False
    shelved_until: datetime | None = None
    active_since: datetime | None = None
    acked_by: str | None = None
    acked_at: datetime | None = None


@dataclass(frozen=True)
class Event:
    kind: EventKind
    level: int = 0  # for "condition"
    user: str | None = None
    comment: str | None = None
    until: datetime | None = None  # for "shelve"


@dataclass(frozen=True)
class Audit:
    """One audited transition."""

    event: str  # activate, escalate, deescalate, clear, ack, reset, shelve, unshelve, suppress, ...
    from_state: S
    to_state: S
    level: int
    t: datetime
    user: str | None = None
    comment: str | None = None


def _move(st: AlarmStatus, ev: Event, now: datetime, name: str, to: S, **changes) -> tuple[AlarmStatus, list[Audit]]:
    new = replace(st, state=to, **changes)
    if to is S.normal:
        new = replace(new, level=0, active_since=None, acked_by=None, acked_at=None)
    return new, [Audit(name, st.state, to, new.level, now, ev.user, ev.comment)]


def _condition(st: AlarmStatus, ev: Event, now: datetime) -> tuple[AlarmStatus, list[Audit]]:
    lvl = ev.level
    if lvl not in (0, 1, 2):
        raise ValueError(f"condition level must be 0, 1 or 2, got {lvl}")
    st = replace(st, condition=lvl)
    s = st.state
    if s in (S.shelved, S.suppressed, S.out_of_service):
        return st, []
    if lvl > 0:
        if s in (S.normal, S.rtn_unack, S.latched):
            return _move(st, ev, now, "activate", S.unack, level=lvl, active_since=now, acked_by=None, acked_at=None)
        if lvl == st.level:
            return st, []
        if s is S.unack:
            return _move(st, ev, now, "escalate" if lvl > st.level else "deescalate", S.unack, level=lvl)
        if lvl > st.level:  # ack: a higher level is news
            return _move(st, ev, now, "escalate", S.unack, level=lvl, acked_by=None, acked_at=None)
        return _move(st, ev, now, "deescalate", S.ack, level=lvl)
    if s is S.unack:
        return _move(st, ev, now, "clear", S.latched if st.latching else S.rtn_unack)
    if s is S.ack:
        return _move(st, ev, now, "clear", S.latched if st.latching else S.normal)
    return st, []


def transition(st: AlarmStatus, ev: Event, now: datetime) -> tuple[AlarmStatus, list[Audit]]:
    """(new status, audit rows) for ``ev`` at ``now``; raises TransitionError for refused actions."""
    s = st.state
    k = ev.kind
    if k == "condition":
        return _condition(st, ev, now)
    if k == "ack":
        if not ev.user:
            raise TransitionError("acknowledgement needs a user")
        if s is S.unack:
            return _move(st, ev, now, "ack", S.ack, acked_by=ev.user, acked_at=now)
        if s is S.rtn_unack:
            return _move(st, ev, now, "ack", S.normal)
        if s is S.latched:
            return _move(st, ev, now, "reset", S.normal)
        return st, []
    if k == "shelve":
        if not ev.user:
            raise TransitionError("shelving needs a user")
        if ev.until is None or ev.until <= now:
            raise TransitionError(f"shelving needs an end time after now, got {ev.until}")
        if s in (S.out_of_service, S.suppressed):
            raise TransitionError(f"cannot shelve an alarm that is {s.value}")
        return _move(st, ev, now, "shelve", S.shelved, shelved_until=ev.until)
    if k in ("unshelve", "tick"):
        if s is not S.shelved:
            if k == "unshelve":
                raise TransitionError(f"alarm is {s.value}, not shelved")
            return st, []
        if k == "tick" and (st.shelved_until is None or now < st.shelved_until):
            return st, []
        return _unshelve(st, ev, now, "unshelve" if k == "unshelve" else "shelve_expired")
    if k == "suppress":
        if s in (S.shelved, S.out_of_service, S.suppressed):
            return st, []
        return _move(st, ev, now, "suppress", S.suppressed, level=0, condition=0, active_since=None)
    if k == "unsuppress":
        if s is not S.suppressed:
            return st, []
        return _move(st, ev, now, "unsuppress", S.normal, condition=0)
    if k == "remove":
        if s is S.out_of_service:
            return st, []
        return _move(st, ev, now, "remove", S.out_of_service, level=0, shelved_until=None, active_since=None)
    if k == "restore":
        if s is not S.out_of_service:
            raise TransitionError(f"alarm is {s.value}, not out of service")
        return _move(st, ev, now, "restore", S.normal, condition=0)
    raise ValueError(f"unknown alarm event {k!r}")


def _unshelve(st: AlarmStatus, ev: Event, now: datetime, name: str) -> tuple[AlarmStatus, list[Audit]]:
    if st.condition > 0:  # still in alarm: annunciate afresh
        return _move(st, ev, now, name, S.unack, shelved_until=None, level=st.condition, active_since=now,
                     acked_by=None, acked_at=None)
    return _move(st, ev, now, name, S.normal, shelved_until=None)
