"""Persistence of the alarm engine: rules CRUD, alarm rows <-> lifecycle status, audit events,
operator actions (ack, shelve, service), event cursor queries, reference classes.

None of these functions commits; the caller does. Operator actions lock the alarm row
(SELECT ... FOR UPDATE on PostgreSQL) so a worker evaluating the same alarm cannot interleave.
"""
from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime, timedelta

import numpy as np
from sqlalchemy import or_, select
from sqlalchemy.orm import Session

from schemas.alarms import (
    ACTIVE_STATES,
    AlarmEventOut,
    AlarmOut,
    AlarmRuleIn,
    AlarmRuleOut,
    AlarmState,
    RuleSpec,
    level_name,
    level_number,
)
from schemas.classes import LearnClassesRequest, ReferenceClass, parse_feature
from service.alarms.classes import learn_classes
from service.alarms.lifecycle import AlarmStatus, Audit, Event, transition
from service.alarms.rules import Condition
from service.store import models as m
from service.store.sql import dialect_insert

# ---------------------------------------------------------------------------------------------
# rules


def _rule_out(r: m.AlarmRule) -> AlarmRuleOut:
    return AlarmRuleOut(id=r.id, name=r.name, machine_id=r.machine_id, enabled=r.enabled,
                        spec=RuleSpec.model_validate(r.spec), created_at=r.created_at, updated_at=r.updated_at)


def _check_machine(session: Session, machine_id: int | None) -> None:
    if machine_id is not None and session.get(m.Machine, machine_id) is None:
        raise LookupError(f"no machine with id {machine_id}")


def create_rule(session: Session, rule: AlarmRuleIn) -> AlarmRuleOut:
    _check_machine(session, rule.machine_id)
    row = m.AlarmRule(machine_id=rule.machine_id, name=rule.name, kind=rule.spec.kind.value, enabled=rule.enabled,
                      spec=rule.spec.model_dump(mode="json"))
    session.add(row)
    session.flush()
    return _rule_out(row)


def get_rule(session: Session, rule_id: int) -> AlarmRuleOut | None:
    row = session.get(m.AlarmRule, rule_id)
    return _rule_out(row) if row is not None else None


def list_rules(session: Session, *, machine_id: int | None = None, enabled: bool | None = None) -> list[AlarmRuleOut]:
    """Rules, optionally those applying to ``machine_id`` (its own and the fleet-wide ones)."""
    q = select(m.AlarmRule).order_by(m.AlarmRule.id)
    if machine_id is not None:
        q = q.where(or_(m.AlarmRule.machine_id == machine_id, m.AlarmRule.machine_id.is_(None)))
    if enabled is not None:
        q = q.where(m.AlarmRule.enabled.is_(enabled))
    return [_rule_out(r) for r in session.execute(q).scalars()]


def update_rule(session: Session, rule_id: int, rule: AlarmRuleIn, *, now: datetime) -> AlarmRuleOut:
    """Replace a rule. Its alarms keep their lifecycle state; their debounce and rate memory restart."""
    row = session.get(m.AlarmRule, rule_id)
    if row is None:
        raise LookupError(f"no alarm rule with id {rule_id}")
    _check_machine(session, rule.machine_id)
    row.machine_id, row.name, row.kind, row.enabled = rule.machine_id, rule.name, rule.spec.kind.value, rule.enabled
    row.spec = rule.spec.model_dump(mode="json")
    row.updated_at = now
    for a in session.execute(select(m.Alarm).where(m.Alarm.rule_id == rule_id)).scalars():
        old = Condition.from_json((a.condition or {}).get("cond"))
        a.condition = {"cond": Condition(level=old.level).to_json(), "memory": {}}
    session.flush()
    return _rule_out(row)


def delete_rule(session: Session, rule_id: int) -> bool:
    """Delete a rule with its alarms and their audit trail (disable it to keep the history)."""
    row = session.get(m.AlarmRule, rule_id)
    if row is None:
        return False
    session.delete(row)
    session.flush()
    return True


# ---------------------------------------------------------------------------------------------
# alarm rows


def status_of(row: m.Alarm, latching: bool) -> AlarmStatus:
    cond = Condition.from_json((row.condition or {}).get("cond"))
    return AlarmStatus(state=AlarmState(row.state), level=level_number(row.level), condition=cond.level,
                       latching=latching, shelved_until=row.shelved_until, active_since=row.active_since,
                       acked_by=row.acked_by, acked_at=row.acked_at)


def apply_status(row: m.Alarm, st: AlarmStatus, now: datetime) -> None:
    row.state = st.state.value
    row.level = level_name(st.level)
    row.shelved_until, row.active_since = st.shelved_until, st.active_since
    row.acked_by, row.acked_at = st.acked_by, st.acked_at
    row.updated_at = now
    cond = Condition.from_json((row.condition or {}).get("cond"))
    if cond.level != st.condition:  # the lifecycle reset the condition (restore, unsuppress)
        row.condition = {**(row.condition or {}), "cond": Condition(level=st.condition).to_json()}


def get_or_create_alarm(session: Session, rule_id: int, machine_id: int, point_id: int, channel: str,
                        now: datetime) -> m.Alarm:
    q = select(m.Alarm).where(m.Alarm.rule_id == rule_id, m.Alarm.point_id == point_id, m.Alarm.channel == channel)
    row = session.execute(q.with_for_update()).scalar_one_or_none()
    if row is not None:
        return row
    session.execute(dialect_insert(session, m.Alarm).values(
        rule_id=rule_id, machine_id=machine_id, point_id=point_id, channel=channel, state=AlarmState.normal.value,
        condition={}, updated_at=now).on_conflict_do_nothing())
    return session.execute(q.with_for_update()).scalar_one()


def _names(session: Session, rows: Sequence[m.Alarm]) -> dict[int, tuple]:
    """alarm id -> (rule name, kind, site, machine, point)."""
    if not rows:
        return {}
    q = (select(m.Alarm.id, m.AlarmRule.name, m.AlarmRule.kind, m.Site.name, m.Machine.name, m.Point.name)
         .join(m.AlarmRule, m.AlarmRule.id == m.Alarm.rule_id)
         .join(m.Machine, m.Machine.id == m.Alarm.machine_id).join(m.Site, m.Site.id == m.Machine.site_id)
         .join(m.Point, m.Point.id == m.Alarm.point_id).where(m.Alarm.id.in_([r.id for r in rows])))
    return {r[0]: tuple(r[1:]) for r in session.execute(q)}


def record_audit(session: Session, row: m.Alarm, audits: Sequence[Audit], *, value: float | None = None,
                 class_name: str | None = None, message: str = "", names: tuple | None = None) -> list[AlarmEventOut]:
    """Insert one alarm_events row per audit entry and return them as AlarmEventOut (ids assigned)."""
    if not audits:
        return []
    names = names or _names(session, [row])[row.id]
    rule_name, kind, site, machine, point = names
    out = []
    for a in audits:
        ev = m.AlarmEvent(alarm_id=row.id, rule_id=row.rule_id, machine_id=row.machine_id, t=a.t, event=a.event,
                          from_state=a.from_state.value, to_state=a.to_state.value, level=level_name(a.level),
                          value=value, class_name=class_name, user=a.user, comment=a.comment, message=message)
        session.add(ev)
        session.flush()
        out.append(event_out(ev, rule_name, kind, site, machine, point, row.channel))
    return out


def event_out(ev: m.AlarmEvent, rule_name, kind, site, machine, point, channel) -> AlarmEventOut:
    return AlarmEventOut(id=ev.id, alarm_id=ev.alarm_id, rule_id=ev.rule_id, rule_name=rule_name, kind=kind,
                         machine_id=ev.machine_id, site=site, machine=machine, point=point, channel=channel, t=ev.t,
                         event=ev.event, from_state=ev.from_state, to_state=ev.to_state, level=ev.level,
                         value=ev.value, class_name=ev.class_name, user=ev.user, comment=ev.comment,
                         message=ev.message)


def _alarm_out(row: m.Alarm, names: tuple) -> AlarmOut:
    rule_name, kind, site, machine, point = names
    cond = Condition.from_json((row.condition or {}).get("cond"))
    return AlarmOut(id=row.id, rule_id=row.rule_id, rule_name=rule_name, kind=kind, machine_id=row.machine_id,
                    site=site, machine=machine, point=point, channel=row.channel, state=row.state, level=row.level,
                    condition_active=cond.level > 0, value=row.value, class_name=row.class_name,
                    shelved_until=row.shelved_until, active_since=row.active_since, acked_by=row.acked_by,
                    acked_at=row.acked_at, updated_at=row.updated_at)


def list_alarms(session: Session, *, machine_id: int | None = None, states: Sequence[AlarmState] | None = None,
                active_only: bool = False, limit: int = 1000) -> list[AlarmOut]:
    """Alarms, newest change first; ``active_only``: the states needing attention (ACTIVE_STATES)."""
    q = select(m.Alarm).order_by(m.Alarm.updated_at.desc(), m.Alarm.id.desc()).limit(limit)
    if machine_id is not None:
        q = q.where(m.Alarm.machine_id == machine_id)
    wanted = set(states or [])
    if active_only:
        wanted = (wanted & ACTIVE_STATES) if wanted else set(ACTIVE_STATES)
    if wanted:
        q = q.where(m.Alarm.state.in_([s.value for s in wanted]))
    rows = list(session.execute(q).scalars())
    names = _names(session, rows)
    return [_alarm_out(r, names[r.id]) for r in rows]


def active_alarms(session: Session, *, machine_id: int | None = None) -> list[AlarmOut]:
    return list_alarms(session, machine_id=machine_id, active_only=True)


def get_alarm(session: Session, alarm_id: int) -> AlarmOut | None:
    row = session.get(m.Alarm, alarm_id)
    return _alarm_out(row, _names(session, [row])[row.id]) if row is not None else None


def list_events(session: Session, *, after_id: int | None = None, machine_id: int | None = None,
                alarm_id: int | None = None, limit: int = 1000) -> list[AlarmEventOut]:
    """Alarm events in id order after ``after_id`` (the SSE Last-Event-ID / REST ``since`` cursor)."""
    q = (select(m.AlarmEvent, m.AlarmRule.name, m.AlarmRule.kind, m.Site.name, m.Machine.name, m.Point.name,
                m.Alarm.channel)
         .join(m.Alarm, m.Alarm.id == m.AlarmEvent.alarm_id).join(m.AlarmRule, m.AlarmRule.id == m.AlarmEvent.rule_id)
         .join(m.Machine, m.Machine.id == m.AlarmEvent.machine_id).join(m.Site, m.Site.id == m.Machine.site_id)
         .join(m.Point, m.Point.id == m.Alarm.point_id).order_by(m.AlarmEvent.id).limit(limit))
    if after_id is not None:
        q = q.where(m.AlarmEvent.id > after_id)
    if machine_id is not None:
        q = q.where(m.AlarmEvent.machine_id == machine_id)
    if alarm_id is not None:
        q = q.where(m.AlarmEvent.alarm_id == alarm_id)
    return [event_out(*r) for r in session.execute(q)]


# ---------------------------------------------------------------------------------------------
# operator actions


def _act(session: Session, alarm_id: int, ev: Event, now: datetime) -> list[AlarmEventOut]:
    row = session.execute(select(m.Alarm).where(m.Alarm.id == alarm_id).with_for_update()).scalar_one_or_none()
    if row is None:
        raise LookupError(f"no alarm with id {alarm_id}")
    rule = session.get(m.AlarmRule, row.rule_id)
    st, audits = transition(status_of(row, bool(rule.spec.get("latching"))), ev, now)
    apply_status(row, st, now)
    return record_audit(session, row, audits, value=row.value, class_name=row.class_name,
                        message=f"{ev.kind} by {ev.user}" if ev.user else ev.kind)


def acknowledge(session: Session, alarm_id: int, *, user: str, comment: str | None = None,
                now: datetime) -> list[AlarmEventOut]:
    """Acknowledge (or reset a latched alarm). Idempotent: [] when there was nothing to acknowledge."""
    return _act(session, alarm_id, Event("ack", user=user, comment=comment), now)


def shelve(session: Session, alarm_id: int, *, user: str, now: datetime, duration_s: float | None = None,
           until: datetime | None = None, comment: str | None = None) -> list[AlarmEventOut]:
    """Timed shelving for ``duration_s`` seconds (or until ``until``)."""
    if (duration_s is None) == (until is None):
        raise ValueError("shelve needs exactly one of duration_s and until")
    if until is None:
        if not duration_s > 0:
            raise ValueError(f"shelving duration must be > 0 s, got {duration_s}")
        until = now + timedelta(seconds=duration_s)
    return _act(session, alarm_id, Event("shelve", user=user, comment=comment, until=until), now)


def unshelve(session: Session, alarm_id: int, *, user: str, now: datetime, comment: str | None = None) -> list[AlarmEventOut]:
    return _act(session, alarm_id, Event("unshelve", user=user, comment=comment), now)


def set_in_service(session: Session, alarm_id: int, in_service: bool, *, user: str, now: datetime,
                   comment: str | None = None) -> list[AlarmEventOut]:
    """Take an alarm out of service (False) or return it to service (True)."""
    return _act(session, alarm_id, Event("restore" if in_service else "remove", user=user, comment=comment), now)


def expire_shelves(session: Session, *, now: datetime) -> list[AlarmEventOut]:
    """Unshelve every alarm whose shelving time is over (call periodically: worker or API)."""
    # Lock every row first (in id order): once the first audit row is written this transaction
    # holds the event-id counter (migration 0003), and must not wait for an alarm row after that.
    ids = session.execute(select(m.Alarm.id).where(m.Alarm.state == AlarmState.shelved.value,
                                                   m.Alarm.shelved_until <= now)
                          .order_by(m.Alarm.id).with_for_update()).scalars().all()
    out: list[AlarmEventOut] = []
    for i in ids:
        out += _act(session, i, Event("tick"), now)
    return out


# ---------------------------------------------------------------------------------------------
# reference classes


def save_classes(session: Session, classes: Sequence[ReferenceClass], *, machine_id: int | None = None) -> list[int]:
    """Insert or replace classes by (machine_id, name); ``machine_id`` None: fleet-wide classes."""
    _check_machine(session, machine_id)
    ids = []
    for c in classes:
        q = select(m.ReferenceClassRow).where(m.ReferenceClassRow.name == c.name)
        q = q.where(m.ReferenceClassRow.machine_id == machine_id if machine_id is not None
                    else m.ReferenceClassRow.machine_id.is_(None))
        row = session.execute(q).scalar_one_or_none()
        if row is None:
            row = m.ReferenceClassRow(machine_id=machine_id, name=c.name)
            session.add(row)
        row.features, row.mean, row.cov, row.n, row.source = c.features, c.mean, c.cov, c.n, c.source
        session.flush()
        ids.append(row.id)
    return ids


def list_classes(session: Session, *, machine_id: int | None = None, include_fleet: bool = True) -> list[ReferenceClass]:
    """Classes of a machine (with the fleet-wide ones unless shadowed by a machine class of that name).
    ``machine_id`` None: fleet-wide classes only."""
    q = select(m.ReferenceClassRow).order_by(m.ReferenceClassRow.name)
    if machine_id is None:
        q = q.where(m.ReferenceClassRow.machine_id.is_(None))
    elif include_fleet:
        q = q.where(or_(m.ReferenceClassRow.machine_id == machine_id, m.ReferenceClassRow.machine_id.is_(None)))
    else:
        q = q.where(m.ReferenceClassRow.machine_id == machine_id)
    by_name: dict[str, m.ReferenceClassRow] = {}
    for r in session.execute(q).scalars():
        if r.name not in by_name or r.machine_id is not None:
            by_name[r.name] = r
    return [ReferenceClass(name=r.name, features=r.features, mean=r.mean, cov=r.cov, n=r.n, source=r.source)
            for r in by_name.values()]


def delete_class(session: Session, name: str, *, machine_id: int | None = None) -> bool:
    q = select(m.ReferenceClassRow).where(m.ReferenceClassRow.name == name)
    q = q.where(m.ReferenceClassRow.machine_id == machine_id if machine_id is not None
                else m.ReferenceClassRow.machine_id.is_(None))
    row = session.execute(q).scalar_one_or_none()
    if row is None:
        return False
    session.delete(row)
    session.flush()
    return True


def feature_matrix(session: Session, req: LearnClassesRequest) -> np.ndarray:
    """Rows of ``req.features`` from the machine's stored, OK poles (one row per window and channel
    in which every needed mode is present)."""
    needed = {req.mode if k is None else k for _, k in map(parse_feature, req.features)}
    P = m.Pole
    q = select(P.window_id, P.channel, P.mode, P.f_hz, P.zeta, P.re, P.im).where(
        P.machine_id == req.machine_id, P.ok.is_(True), P.mode.in_(sorted(needed)))
    if req.t_from_ns is not None:
        q = q.where(P.t_ns >= req.t_from_ns)
    if req.t_to_ns is not None:
        q = q.where(P.t_ns < req.t_to_ns)
    if req.rpm_min is not None:
        q = q.where(P.speed_rpm >= req.rpm_min)
    if req.rpm_max is not None:
        q = q.where(P.speed_rpm <= req.rpm_max)
    if req.channel is not None:
        q = q.where(P.channel == req.channel)
    groups: dict[tuple[int, str], dict[int, tuple]] = {}
    for w, ch, mode, f, z, re, im in session.execute(q.order_by(P.t_ns, P.id)):
        groups.setdefault((w, ch), {}).setdefault(mode, {"f_hz": f, "zeta": z, "re": re, "im": im})
    rows = []
    for poles in groups.values():
        if needed <= poles.keys():
            rows.append([poles[req.mode if k is None else k][field] for field, k in map(parse_feature, req.features)])
    return np.array(rows, dtype=float).reshape(-1, len(req.features))


def learn_from_store(session: Session, req: LearnClassesRequest) -> list[ReferenceClass]:
    """Learn reference classes from stored history (Gaussian mixture) and save them if ``req.save``."""
    _check_machine(session, req.machine_id)
    x = feature_matrix(session, req)
    span = f"t=[{req.t_from_ns},{req.t_to_ns})" if req.t_from_ns or req.t_to_ns else "all"
    source = f"gmm k={req.n_components} machine={req.machine_id} mode={req.mode} {span} n={len(x)}"
    classes = learn_classes(x, req.features, n_components=req.n_components, names=req.names, prefix=req.prefix,
                            source=source)
    if req.save:
        save_classes(session, classes, machine_id=req.machine_id)
    return classes


__all__ = [
    "acknowledge", "active_alarms", "create_rule", "delete_class", "delete_rule", "expire_shelves", "feature_matrix",
    "get_alarm", "get_rule", "learn_from_store", "list_alarms", "list_classes", "list_events", "list_rules",
    "save_classes", "set_in_service", "shelve", "unshelve", "update_rule",
]
