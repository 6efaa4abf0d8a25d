"""The ``diagnosis`` rule kind: one step of the ISA-18.2 lifecycle per diagnosed run.

A run's diagnosis is one observation of the whole run (no debounce, no speed band): a named cause
whose gain exceeds the rule's alert setpoint is condition level 1 (alert: an advisory), ``none``
is level 0 (it clears), ``unexplained`` holds the condition (the model could not tell). The alarm
row is the rule's on the run's point, channel ``"run"``; ``class_name`` carries the cause and
``value`` its gain, so the alarm list names the cause; a later run that names another cause while
the alarm stays at its level is a ``reclassify`` event (state unchanged, the old and new cause in
its comment), so the change reaches the event log, SSE and OPC UA. Acknowledge, shelve and out-of-service are
the ordinary operator actions on that row (:mod:`service.alarms.store`).

Called by the diagnoser (:mod:`service.jobs.alarm`) in the transaction that stores the report;
does not commit.
"""
from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import or_, select
from sqlalchemy.orm import Session

from schemas.alarms import AlarmEventOut, AlarmRuleIn, RuleKind, RuleSpec
from service.alarms import store as st
from service.alarms.lifecycle import Audit, Event, transition
from service.alarms.rules import Condition
from service.store import models as m

CHANNEL = "run"
NOT_NAMED = ("none", "unexplained")
DEFAULT_RULE = "diagnosis: named cause"


@dataclass(frozen=True)
class RunVerdict:
    """What one diagnosis says, and where: the alarm's source and the event text."""

    machine_id: int
    point_id: int
    run_id: int
    cause: str
    gain: float
    names: tuple[str, str, str]  # site, machine, point
    run_label: str = ""


def condition_level(spec: RuleSpec, cause: str, gain: float, current: int) -> int:
    """1 for a named cause above the setpoint, 0 for ``none`` (or a named one below it), ``current``
    for ``unexplained``."""
    if cause == "unexplained":
        return current
    if cause in NOT_NAMED:
        return 0
    return 1 if gain > spec.alert_setpoint else 0


def message(v: RunVerdict, level: int) -> str:
    site, machine, point = v.names
    where = f"{machine}/{point}"
    run = f"run {v.run_id}" + (f" ({v.run_label})" if v.run_label else "")
    if v.cause in NOT_NAMED:
        return f"{where} {run}: diagnosis {v.cause}"
    return f"{where} {run}: diagnosis names {v.cause} (held-out gain {v.gain:.2f})" + (" (alert)" if level else "")


# The default rule annunciates a named cause only with a margin over the diagnosis' own naming
# threshold (gain_min 0.10, service.diagnosis.diagnose): a verdict within 1.5 x that threshold is
# in the report but not an alarm (alarm management: an advisory should be worth an operator's
# look; on the demo's healthy fan-1 one coastdown of four was named rub at gain 0.11).
DEFAULT_ALERT_GAIN = 0.15


def ensure_default_rule(session: Session) -> int | None:
    """Create the fleet-wide ``diagnosis`` rule (alert at gain ``DEFAULT_ALERT_GAIN``) when no
    diagnosis rule exists at all, so a named cause alarms out of the box; an engineer may disable,
    edit or replace it. Its id, or None when diagnosis rules exist already."""
    found = session.execute(select(m.AlarmRule.id).where(m.AlarmRule.kind == RuleKind.diagnosis.value).limit(1)).first()
    if found is not None:
        return None
    spec = RuleSpec(kind=RuleKind.diagnosis, alert=DEFAULT_ALERT_GAIN)
    return st.create_rule(session, AlarmRuleIn(name=DEFAULT_RULE, spec=spec)).id


def evaluate_run(session: Session, v: RunVerdict, *, now: datetime) -> list[AlarmEventOut]:
    """Step every enabled ``diagnosis`` rule of the machine (its own and fleet-wide) on one verdict."""
    if now.tzinfo is None:
        raise ValueError("evaluate_run needs an aware UTC 'now'")
    rules = list(session.execute(
        select(m.AlarmRule).where(m.AlarmRule.enabled.is_(True), m.AlarmRule.kind == RuleKind.diagnosis.value,
                                  or_(m.AlarmRule.machine_id == v.machine_id, m.AlarmRule.machine_id.is_(None)))
        .order_by(m.AlarmRule.id)).scalars())
    pending = []
    for rule in rules:
        spec = RuleSpec.model_validate(rule.spec)
        if spec.point is not None and spec.point != v.names[2]:
            continue
        row = st.get_or_create_alarm(session, rule.id, v.machine_id, v.point_id, CHANNEL, now)
        status = st.status_of(row, spec.latching)
        audits = []
        status, a = transition(status, Event("tick"), now)  # a timed shelving that is over ends here too
        audits += a
        level = condition_level(spec, v.cause, v.gain, status.condition)
        status, a = transition(status, Event("condition", level=level), now)
        audits += a
        # the same level with another named cause (preload, then looseness): the operator's alarm
        # now says something else, so it is an event of its own, not a silent edit of class_name
        # (asked of the condition's step only: a shelving that ended on the tick is no such event)
        if level and not a and row.class_name not in (None, v.cause) and v.cause not in NOT_NAMED:
            audits.append(Audit("reclassify", status.state, status.state, status.level, now,
                                comment=f"cause {row.class_name} -> {v.cause}"))
        st.apply_status(row, status, now)
        row.condition = {"cond": Condition(level=level).to_json(),
                         "memory": {"run_id": v.run_id, "cause": v.cause, "gain": v.gain}}
        if v.cause != "unexplained":
            row.value, row.class_name = float(v.gain), v.cause
        pending.append((row, audits, (rule.name, rule.kind, *v.names), message(v, level)))
    # audit rows after every alarm row is locked (the event-id counter lock comes last: see engine.evaluate)
    events: list[AlarmEventOut] = []
    for row, audits, names, text in pending:
        events += st.record_audit(session, row, audits, value=row.value, class_name=row.class_name, message=text,
                                  names=names)
    return events
