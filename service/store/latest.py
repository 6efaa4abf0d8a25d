"""The newest rows per machine (what the compact state a SCADA system polls is made of), window
counts and the stored-sequence check the acks use."""
from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime

from sqlalchemy import and_, func, select
from sqlalchemy.orm import Session

from service.store import models as m
from service.store.times import to_ns


def latest_windows(session: Session, machine_ids: list[int]) -> dict[int, list[tuple[m.Window, str]]]:
    """Per machine id, the latest stored window (highest id) of each point, with the point name.

    Not the highest seq: an edge with a new buffer file (a new epoch) numbers from 0 again. max(id)
    per point is one probe on the (point_id, id) index, so the cost grows with the number of
    points, not with the history."""
    if not machine_ids:
        return {}
    last_id = (
        select(func.max(m.Window.id)).where(m.Window.point_id == m.Point.id).correlate(m.Point).scalar_subquery()
    )
    rows = session.execute(
        select(m.Window, m.Point.name, m.Point.machine_id)
        .join(m.Point, m.Point.id == m.Window.point_id)
        .where(m.Point.machine_id.in_(machine_ids), m.Window.id == last_id)
        .order_by(m.Point.name)
    )
    out: dict[int, list[tuple[m.Window, str]]] = {}
    for w, pname, mid in rows:
        out.setdefault(mid, []).append((w, pname))
    return out


def latest_modes(session: Session, machine_ids: list[int]) -> dict[int, list[tuple[m.Pole, str]]]:
    """Per machine id, the latest pole of every (point, channel, mode), with the point name.

    The mode tracks keep each mode's last time, so this is one probe per mode on the
    (machine, point, t) index instead of a scan of the history."""
    if not machine_ids:
        return {}
    P, T = m.Pole, m.ModeTrack
    rows = session.execute(
        select(P, m.Point.name)
        .join(T, and_(T.point_id == P.point_id, T.channel == P.channel, T.mode == P.mode, T.last_t_ns == P.t_ns))
        .join(m.Point, m.Point.id == P.point_id)
        .where(P.machine_id.in_(machine_ids), T.machine_id.in_(machine_ids))
        .order_by(m.Point.name, P.channel, P.mode, P.id.desc())
    )
    out: dict[int, list[tuple[m.Pole, str]]] = {}
    seen: set[tuple[int, str, int]] = set()
    for p, pname in rows:
        k = (p.point_id, p.channel, p.mode)
        if k not in seen:  # a replayed window can repeat a time: keep the newest row
            seen.add(k)
            out.setdefault(p.machine_id, []).append((p, pname))
    return out


def machine_alarms(session: Session, machine_ids: list[int]) -> dict[int, list[tuple[m.Alarm, str, str]]]:
    """Per machine id, its alarms with rule name and point name."""
    if not machine_ids:
        return {}
    rows = session.execute(
        select(m.Alarm, m.AlarmRule.name, m.Point.name)
        .join(m.AlarmRule, m.AlarmRule.id == m.Alarm.rule_id)
        .join(m.Point, m.Point.id == m.Alarm.point_id)
        .where(m.Alarm.machine_id.in_(machine_ids))
        .order_by(m.Alarm.id)
    )
    out: dict[int, list[tuple[m.Alarm, str, str]]] = {}
    for a, rname, pname in rows:
        out.setdefault(a.machine_id, []).append((a, rname, pname))
    return out


def count_windows(
    session: Session, *, machine_id: int | None = None, point_id: int | None = None,
    t_from: datetime | int | None = None, t_to: datetime | int | None = None, ok: bool | None = None,
) -> int:
    """Number of stored windows matching the filters (``t_to`` exclusive, on window start)."""
    q = select(func.count()).select_from(m.Window)
    if machine_id is not None:
        q = q.join(m.Point, m.Point.id == m.Window.point_id).where(m.Point.machine_id == machine_id)
    if point_id is not None:
        q = q.where(m.Window.point_id == point_id)
    t_from, t_to = to_ns(t_from), to_ns(t_to)
    if t_from is not None:
        q = q.where(m.Window.t0_ns >= t_from)
    if t_to is not None:
        q = q.where(m.Window.t0_ns < t_to)
    if ok is not None:
        q = q.where(m.Window.ok.is_(ok))
    return session.execute(q).scalar_one()


def stored_seqs(session: Session, point_id: int, seqs: Sequence[int]) -> list[int]:
    """Which of ``seqs`` are stored for ``point_id`` (for acknowledging to the edge)."""
    if not seqs:
        return []
    return sorted(session.execute(
        select(m.Window.seq).where(m.Window.point_id == point_id, m.Window.seq.in_(list(seqs)))).scalars())


def window_states(session: Session, window_ids: set[int]) -> dict[int, tuple[str, int | None]]:
    """{window_id: (transient state, run_id)} of stored windows."""
    if not window_ids:
        return {}
    rows = session.execute(select(m.Window.id, m.Window.state, m.Window.run_id).where(m.Window.id.in_(window_ids)))
    return {r.id: (r.state, r.run_id) for r in rows}
