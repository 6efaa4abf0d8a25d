"""``evaluate``: run a machine's enabled rules over the pole frames of one new window.

The worker calls it after ``save_window`` returned True, in the same transaction, then commits and
publishes the returned events on ``pw/<site>/<machine>/alarms``. The logic is in the pure modules
(:mod:`service.alarms.rules`, :mod:`service.alarms.lifecycle`); this file loads and stores.
"""
from __future__ import annotations

import logging
from collections.abc import Sequence
from datetime import datetime

from sqlalchemy import or_, select
from sqlalchemy.orm import Session

from schemas.alarms import AlarmEventOut, AlarmState, RuleKind, RuleSpec, level_name
from schemas.poles import PoleFrame
from service.alarms import store as st
from service.alarms.lifecycle import Event, transition
from service.alarms.rules import Condition, Observation, applies_to, step
from service.store import models as m
from service.store.writes import ensure_point

_log = logging.getLogger("polewatch.alarms")


def event_message(spec: RuleSpec, frame: PoleFrame, value: float | None, mode: int | None, level: int,
                  class_name: str | None) -> str:
    """The human-readable line of an alarm event: where, what was measured, level, nearest class."""
    where = f"{frame.machine}/{frame.point}/{frame.channel}"
    if value is None:
        return where
    zeta = f"zeta + {spec.zeta_sigma:g} sd" if spec.zeta_sigma else "zeta"
    what = {RuleKind.damping_floor: zeta, RuleKind.region: "region r", RuleKind.distance: f"d({spec.class_name})",
            RuleKind.rate: f"|d{spec.quantity}/dt|"}[spec.kind]
    text = f"{where} mode {mode}: {what} = {value:.4g}"
    if level:
        text += f" ({level_name(level)})"
    if class_name:
        text += f", nearest class {class_name}"
    return text


def evaluate(session: Session, frames: Sequence[PoleFrame], *, now: datetime) -> list[AlarmEventOut]:
    """Evaluate the enabled rules of each frame's machine; persist state changes and audit rows.

    Returns the events that changed something, in id order. A rule that cannot be evaluated (e.g.
    its reference class is missing) is logged and skipped; it never stops the others.
    """
    if now.tzinfo is None:
        raise ValueError("evaluate needs an aware UTC 'now'")
    # Audit rows are written after every alarm row is evaluated: the first event insert takes the
    # event-id counter lock (migration 0003) until commit, so it must come after this call's alarm
    # row locks, or a concurrent operator action on one of them would deadlock with us.
    pending: list[tuple] = []
    rule_cache: dict[int, list[m.AlarmRule]] = {}
    for frame in frames:
        _, machine_id, point_id = ensure_point(session, frame.site, frame.machine, frame.point)
        if machine_id not in rule_cache:
            rule_cache[machine_id] = list(session.execute(
                select(m.AlarmRule).where(m.AlarmRule.enabled.is_(True),
                                          or_(m.AlarmRule.machine_id == machine_id, m.AlarmRule.machine_id.is_(None)))
                .order_by(m.AlarmRule.id)).scalars())
        rules = rule_cache[machine_id]
        if not rules:
            continue
        obs = Observation.from_frame(frame)
        classes = None
        for rule in rules:
            try:
                spec = RuleSpec.model_validate(rule.spec)
                if not applies_to(spec, obs):
                    continue
                if spec.kind is RuleKind.distance and classes is None:
                    classes = {c.name: c for c in st.list_classes(session, machine_id=machine_id)}
                pending.append(_evaluate_rule(session, rule, spec, frame, obs, machine_id, point_id, classes or {}, now))
            except (LookupError, ValueError) as exc:  # pydantic's ValidationError is a ValueError
                _log.warning("alarm rule %s (%s) skipped for %s/%s/%s: %s", rule.id, rule.name, frame.machine,
                             frame.point, frame.channel, exc)
    events: list[AlarmEventOut] = []
    for row, audits, kw in pending:
        events += st.record_audit(session, row, audits, **kw)
    return events


def advance_alarm(row, spec: RuleSpec, obs: Observation, classes: dict, now: datetime):
    """Step one alarm row (already locked) through one observation: shelving expiry, transient
    suppression, the rule's condition and the ISA-18.2 lifecycle. Updates ``row`` in place;
    returns (audit transitions, condition level, measurement or None)."""
    status = st.status_of(row, spec.latching)
    audits = []
    # Timed shelving ends on data arrival too, not only on the periodic expire_shelves.
    status, a = transition(status, Event("tick"), now)
    audits += a
    if spec.suppress_in_transient:
        kind = "suppress" if obs.in_transient else "unsuppress"
        status, a = transition(status, Event(kind), now)
        audits += a
    stored = row.condition or {}
    cond = Condition.from_json(stored.get("cond"))
    if cond.level != status.condition:  # lifecycle reset the condition (unsuppress, restore)
        cond = Condition(level=status.condition)
    memory = stored.get("memory", {})
    result = None
    if status.state is not AlarmState.suppressed:
        result = step(spec, obs, cond, memory, classes)
        cond, memory = result.condition, result.memory
        status, a = transition(status, Event("condition", level=cond.level), now)
        audits += a
    st.apply_status(row, status, now)
    row.condition = {"cond": cond.to_json(), "memory": memory}
    meas = result.measurement if result is not None else None
    if meas is not None:
        row.value, row.class_name = meas.value, meas.class_name
    return audits, cond.level, meas


def _evaluate_rule(session, rule, spec, frame, obs, machine_id, point_id, classes, now) -> tuple:
    """Step one rule on one frame and update its alarm row; (row, audits, record_audit keywords)."""
    row = st.get_or_create_alarm(session, rule.id, machine_id, point_id, frame.channel, now)
    names = (rule.name, rule.kind, frame.site, frame.machine, frame.point)
    audits, level, meas = advance_alarm(row, spec, obs, classes, now)
    return row, audits, dict(
        value=row.value, class_name=row.class_name, names=names,
        message=event_message(spec, frame, meas.value if meas else None, meas.mode if meas else None, level,
                         meas.class_name if meas else None))
