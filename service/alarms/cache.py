"""Batched alarm evaluation for the worker: the rules of every machine cached across batches, the
alarm rows of a whole batch of windows locked (in id order) and created in two statements,
written back in one UPDATE, the audit rows inserted in one INSERT ... RETURNING id (plain rows, no
ORM objects). On PostgreSQL each of these is one statement of constant text with binary array
parameters (prepared once per connection), and the write-back and the audit insert are a single
statement: a batch costs three round trips here (rules, lock, write) whatever its size.

Same results as calling :func:`service.alarms.evaluate` window after window in one transaction
(the tests hold the two equal): the same pure logic (:func:`service.alarms.rules.step`,
:func:`service.alarms.lifecycle.transition`) runs over the same rows in the same order; only the
loading and storing is grouped.

Rule cache invalidation is exact, not timed: each batch reads ``(id, machine_id, name, kind,
enabled, spec)`` of ``alarm_rules`` in one query (a handful of rows) and re-parses the specs
only when that listing changed, so a rule created, edited, disabled or deleted by the API after the
worker started is seen by the next batch.
"""
from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime

from sqlalchemy import bindparam, select
from sqlalchemy.orm import Session

from schemas.alarms import AlarmEventOut, AlarmState, RuleKind, RuleSpec, level_name
from schemas.poles import PoleFrame
from service.alarms import store as st
from service.alarms.engine import advance_alarm, event_message
from service.alarms.rules import Observation, applies_to
from service.store import models as m
from service.store import pgarrays
from service.store.pgbulk import arrays, cursor_of
from service.store.sql import dialect_insert

__all__ = ["RuleSnapshot", "RuleCache", "evaluate_batch"]

_log = logging.getLogger("polewatch.alarms")  # same logger as evaluate: one place to watch skipped rules


@dataclass(frozen=True)
class RuleSnapshot:
    """An enabled rule as the worker needs it; ``spec`` None when the stored spec does not parse
    (``error`` says why: the rule is skipped with a warning, as :func:`evaluate` does)."""

    id: int
    machine_id: int | None
    name: str
    kind: str
    spec: RuleSpec | None
    error: str | None = None


_RULE_COLS = ("id", "machine_id", "name", "kind", "enabled", "spec")
_PG_RULES = f"SELECT {', '.join(_RULE_COLS)} FROM alarm_rules ORDER BY id"


class RuleCache:
    """Enabled rules per machine, refreshed when the ``alarm_rules`` listing changes."""

    def __init__(self) -> None:
        self._listing: tuple | None = None
        self._rules: list[RuleSnapshot] = []
        self._per_machine: dict[int, list[RuleSnapshot]] = {}
        self.reloads = 0  # how often the specs were parsed (observable in tests)

    def refresh(self, session: Session) -> None:
        """One query; re-parse only if a rule was added, changed or removed since the last call."""
        if session.get_bind().dialect.name == "postgresql":  # the same query, prepared once per connection
            with cursor_of(session) as cur:
                cur.execute(_PG_RULES)
                rows = [_Row(dict(zip(_RULE_COLS, r))) for r in cur.fetchall()]
        else:
            t = m.AlarmRule.__table__
            rows = session.execute(select(*(t.c[c] for c in _RULE_COLS)).order_by(t.c.id)).all()
        listing = tuple((r.id, r.machine_id, r.name, r.kind, r.enabled, json.dumps(r.spec, sort_keys=True))
                        for r in rows)
        if listing == self._listing:
            return
        rules = []
        for r in rows:
            if not r.enabled:
                continue
            try:
                rules.append(RuleSnapshot(r.id, r.machine_id, r.name, r.kind, RuleSpec.model_validate(r.spec)))
            except ValueError as exc:  # pydantic's ValidationError is a ValueError
                rules.append(RuleSnapshot(r.id, r.machine_id, r.name, r.kind, None, str(exc)))
        self._listing, self._rules, self._per_machine = listing, rules, {}
        self.reloads += 1

    def invalidate(self) -> None:
        self._listing, self._rules, self._per_machine = None, [], {}

    def rules_for(self, machine_id: int) -> list[RuleSnapshot]:
        """The machine's own and the fleet-wide enabled rules, in id order (as :func:`evaluate`)."""
        got = self._per_machine.get(machine_id)
        if got is None:
            got = self._per_machine[machine_id] = [r for r in self._rules
                                                   if r.machine_id is None or r.machine_id == machine_id]
        return got


class _Row:
    """An ``alarms`` row as a plain object: the attributes :func:`service.alarms.store.status_of` /
    ``apply_status`` read and write, without ORM identity-map and unit-of-work costs."""

    def __init__(self, mapping) -> None:
        self.__dict__.update(mapping)


_ALARM = m.Alarm.__table__
_EVENT = m.AlarmEvent.__table__
_STATE_COLS = ("state", "level", "condition", "value", "class_name", "shelved_until", "active_since", "acked_by",
               "acked_at", "updated_at")
_UPDATE = (_ALARM.update().where(_ALARM.c.id == bindparam("b_id"))
           .values({c: bindparam(f"b_{c}") for c in _STATE_COLS}))
_INSERT_EVENTS = _EVENT.insert().returning(_EVENT.c.id, sort_by_parameter_order=True)


def _lock_alarms(session: Session, keys: set[tuple[int, int, int, str]], now: datetime) -> dict:
    """Alarm rows for ``keys`` = {(rule_id, machine_id, point_id, channel)}, locked FOR UPDATE (in
    id order), created (state normal) when absent; {(rule_id, point_id, channel): row}."""
    if not keys:
        return {}
    pg = session.get_bind().dialect.name == "postgresql"
    A = _ALARM.c

    def fetch(ks) -> dict:
        if pg:  # exactly the keys, one statement of constant text (prepared once per connection)
            ks = sorted(ks)
            with cursor_of(session) as cur:
                cur.execute(_PG_LOCK, [pgarrays.I4([k[0] for k in ks]), pgarrays.I4([k[2] for k in ks]),
                                       pgarrays.Text([k[3] for k in ks])])
                names = [d.name for d in cur.description]
                rows = [_Row(_utc(dict(zip(names, r)))) for r in cur.fetchall()]
        else:
            q = (select(_ALARM).where(A.rule_id.in_(sorted({k[0] for k in ks})),
                                      A.point_id.in_(sorted({k[2] for k in ks})))
                 .order_by(A.id).with_for_update())
            rows = [_Row(r._mapping) for r in session.execute(q)]
        return {(r.rule_id, r.point_id, r.channel): r for r in rows}

    rows = fetch(keys)
    missing = sorted(k for k in keys if (k[0], k[2], k[3]) not in rows)
    if missing:
        session.execute(dialect_insert(session, _ALARM).on_conflict_do_nothing(), [
            dict(rule_id=r, machine_id=mid, point_id=pid, channel=ch, state=AlarmState.normal.value, condition={},
                 level=None, value=None, class_name=None, shelved_until=None, active_since=None, acked_by=None,
                 acked_at=None, updated_at=now) for r, mid, pid, ch in missing])
        rows.update(fetch(missing))
    return rows


_ALARM_COLS = ("id", "rule_id", "machine_id", "point_id", "channel") + _STATE_COLS
_TIMES = ("shelved_until", "active_since", "acked_at", "updated_at")
_PG_LOCK = (f"SELECT {', '.join('a.' + c for c in _ALARM_COLS)} FROM alarms AS a "
            "JOIN unnest(%b::int4[], %b::int4[], %b::text[]) AS k(rule_id, point_id, channel) "
            "ON a.rule_id = k.rule_id AND a.point_id = k.point_id AND a.channel = k.channel "
            "ORDER BY a.id FOR UPDATE OF a")
_UPDATE_COLS = (("id", "int4"), ("state", "text"), ("level", "text"), ("condition", "text"), ("value", "float8"),
                ("class_name", "text"), ("shelved_until", "timestamptz"), ("active_since", "timestamptz"),
                ("acked_by", "text"), ("acked_at", "timestamptz"), ("updated_at", "timestamptz"))
_PG_UPDATE = (
    f"UPDATE alarms AS a SET {', '.join(f'{c} = v.{c}' + ('::json' if c == 'condition' else '') for c in _STATE_COLS)} "
    f"FROM unnest({', '.join(f'%b::{t}[]' for _, t in _UPDATE_COLS)}) AS v({', '.join(c for c, _ in _UPDATE_COLS)}) "
    "WHERE a.id = v.id")
_EVENT_COLS = ("alarm_id", "rule_id", "machine_id", "t", "event", "from_state", "to_state", "level", "value",
               "class_name", "user", "comment", "message")
_EVENT_TYPES = ("int4", "int4", "int4", "timestamptz", "text", "text", "text", "text", "float8", "text", "text",
                "text", "text")
_PG_EVENTS = (
    f"INSERT INTO alarm_events ({', '.join(f'{chr(34)}{c}{chr(34)}' for c in _EVENT_COLS)}) "
    f"SELECT {', '.join(f'v.{chr(34)}{c}{chr(34)}' for c in _EVENT_COLS)} "
    f"FROM unnest({', '.join(f'%b::{t}[]' for t in _EVENT_TYPES)}) WITH ORDINALITY "
    f"AS v({', '.join(f'{chr(34)}{c}{chr(34)}' for c in _EVENT_COLS)}, ord) ORDER BY v.ord RETURNING id")


_PG_UPDATE_EVENTS = f"WITH u AS ({_PG_UPDATE}) {_PG_EVENTS}"


def _utc(row: dict) -> dict:
    """psycopg hands timestamptz back in the session's time zone; the models give UTC."""
    for c in _TIMES:
        if row[c] is not None:
            row[c] = row[c].astimezone(UTC)
    return row


def _write_back(session: Session, rows: list[_Row], events: list[dict]) -> list[int]:
    """Write the evaluated alarm ``rows`` (in id order) back and insert the audit rows ``events``;
    the events' ids in ``events`` order (= evaluation order)."""
    if session.get_bind().dialect.name == "postgresql":
        if not rows:
            return []
        update = arrays([dict(r.__dict__, condition=json.dumps(r.condition)) for r in rows], _UPDATE_COLS)
        with cursor_of(session) as cur:
            if not events:
                cur.execute(_PG_UPDATE, update)
                return []
            # both in one statement (one round trip): the UPDATE as a data-modifying CTE
            cur.execute(_PG_UPDATE_EVENTS, update + arrays(events, tuple(zip(_EVENT_COLS, _EVENT_TYPES))))
            # inserted in ``ord`` order, and both the commit-order trigger (migration 0003) and
            # the sequence hand out increasing ids in insertion order: ascending ids = events order
            return sorted(r[0] for r in cur.fetchall())
    if rows:
        session.execute(_UPDATE, [dict(b_id=r.id, **{f"b_{c}": getattr(r, c) for c in _STATE_COLS}) for r in rows])
    return session.execute(_INSERT_EVENTS, events).scalars().all() if events else []


def evaluate_batch(session: Session, windows: Sequence[tuple[Sequence[PoleFrame], int, int]], *, now: datetime,
                   rules: RuleCache) -> list[list[AlarmEventOut]]:
    """Evaluate the rules over the pole frames of several new windows, in order.

    windows: ``(frames, machine_id, point_id)`` per window (ids from the store); rules: a
    :class:`RuleCache` (refreshed here). Returns the events of each window, as :func:`evaluate`
    would return them had it been called window by window in the same transaction.
    """
    if now.tzinfo is None:
        raise ValueError("evaluate_batch needs an aware UTC 'now'")
    rules.refresh(session)
    plan = []  # per window: [(frame, obs, [rules that apply])]
    keys: set[tuple[int, int, int, str]] = set()
    for frames, machine_id, point_id in windows:
        todo = []
        rs = rules.rules_for(machine_id)
        if rs:
            for frame in frames:
                obs = Observation.from_frame(frame)
                use = []
                for rule in rs:
                    if rule.spec is None:
                        _log.warning("alarm rule %s (%s) skipped for %s/%s/%s: %s", rule.id, rule.name, frame.machine,
                                     frame.point, frame.channel, rule.error)
                        continue
                    if applies_to(rule.spec, obs):
                        use.append(rule)
                        keys.add((rule.id, machine_id, point_id, frame.channel))
                todo.append((frame, obs, use))
        plan.append(todo)
    alarms = _lock_alarms(session, keys, now)
    classes: dict[int, dict] = {}
    pending: list[tuple[int, dict, tuple]] = []  # (window index, event values, names)
    touched: dict[int, _Row] = {}
    for wi, ((_, machine_id, point_id), todo) in enumerate(zip(windows, plan)):
        for frame, obs, use in todo:
            for rule in use:
                try:
                    if rule.spec.kind is RuleKind.distance and machine_id not in classes:
                        classes[machine_id] = {c.name: c for c in st.list_classes(session, machine_id=machine_id)}
                    row = alarms[(rule.id, point_id, frame.channel)]
                    for ev, names in _evaluate_rule(row, rule, frame, obs, classes.get(machine_id, {}), now):
                        pending.append((wi, ev, names))
                    touched[row.id] = row
                except (LookupError, ValueError) as exc:
                    _log.warning("alarm rule %s (%s) skipped for %s/%s/%s: %s", rule.id, rule.name, frame.machine,
                                 frame.point, frame.channel, exc)
    # one UPDATE of every evaluated alarm row (apply_status stamps updated_at), then one INSERT
    # of all audit rows (after every alarm row lock: the first event takes the event-id counter
    # until commit); their ids in evaluation order
    ids = _write_back(session, sorted(touched.values(), key=lambda r: r.id), [ev for _, ev, _ in pending])
    out: list[list[AlarmEventOut]] = [[] for _ in windows]
    if pending:
        for (wi, ev, (rule_name, kind, site, machine, point, channel)), eid in zip(pending, ids):
            out[wi].append(st.event_out(_Row(dict(ev, id=eid)), rule_name, kind, site, machine, point, channel))
    return out


def _evaluate_rule(row: _Row, rule: RuleSnapshot, frame: PoleFrame, obs: Observation, classes: dict,
                   now: datetime) -> list[tuple[dict, tuple]]:
    """:func:`service.alarms.engine._evaluate_rule` on a row already locked; the audit rows as values."""
    spec = rule.spec
    audits, level, meas = advance_alarm(row, spec, obs, classes, now)
    if not audits:
        return []
    message = event_message(spec, frame, meas.value if meas else None, meas.mode if meas else None, level,
                            meas.class_name if meas else None)
    names = (rule.name, rule.kind, frame.site, frame.machine, frame.point, row.channel)
    return [(dict(alarm_id=row.id, rule_id=row.rule_id, machine_id=row.machine_id, t=a.t, event=a.event,
                  from_state=a.from_state.value, to_state=a.to_state.value, level=level_name(a.level), value=row.value,
                  class_name=row.class_name, user=a.user, comment=a.comment, message=message), names)
            for a in audits]
