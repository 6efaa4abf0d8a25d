"""When a run is over: close it and queue its diagnosis, by polling the store.

A run (a startup or a coastdown, table ``runs``) is closed when

- a point of its machine has a newer window outside the run (the edge has moved on: steady state,
  the other transient, or a stop), or
- no window came for ``close_after_s`` (wall clock against the run's last window time: the
  machine went silent, e.g. the edge was switched off at the end of a coastdown).

Closing and queueing happen in one transaction (``UPDATE runs SET closed = true WHERE NOT closed``
then the idempotent enqueue), so a run is queued exactly once whoever closes it. Runs of machines
without a bound model are closed but not queued unless a default rig is given (the diagnoser's
``--default-rig``): there is nothing to diagnose them against.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from service.jobs import queue
from service.store import models as m


@dataclass(frozen=True)
class Closed:
    run_id: int
    machine_id: int
    queued: bool


def _latest_windows(session: Session, machine_id: int) -> list[tuple[int, int | None]]:
    """(t0_ns, run_id) of the newest window of each point of the machine (index ix_windows_point_id)."""
    out = []
    for pid in session.execute(select(m.Point.id).where(m.Point.machine_id == machine_id)).scalars():
        row = session.execute(select(m.Window.t0_ns, m.Window.run_id).where(m.Window.point_id == pid)
                              .order_by(m.Window.id.desc()).limit(1)).first()
        if row is not None:
            out.append((row[0], row[1]))
    return out


def is_over(run: m.Run, latest: list[tuple[int, int | None]], *, now_ns: int, close_after_s: float) -> bool:
    """The closing rule of the module docstring, on the newest windows of the machine's points."""
    if any(rid != run.id and t0 > run.t_end_ns for t0, rid in latest):
        return True
    return now_ns - run.t_end_ns > close_after_s * 1e9


def close_runs(session_factory, *, close_after_s: float = 120.0, now: datetime, default_rig: str | None = None,
               now_ns: int | None = None, limit: int = 500) -> list[Closed]:
    """Close the runs that are over and queue their diagnoses; what was closed (oldest first).

    Runs are looked at in start order, so a machine's jobs queue in the order its runs happened
    (the baseline learns from the first ones).
    """
    now_ns = time.time_ns() if now_ns is None else now_ns
    out: list[Closed] = []
    with session_factory() as s:
        runs = list(s.execute(select(m.Run).where(m.Run.closed.is_(False))
                              .order_by(m.Run.t_start_ns, m.Run.id).limit(limit)).scalars())
        latest: dict[int, list] = {}
        modelled: dict[int, bool] = {}
        for run in runs:
            if run.machine_id not in latest:
                latest[run.machine_id] = _latest_windows(s, run.machine_id)
            if not is_over(run, latest[run.machine_id], now_ns=now_ns, close_after_s=close_after_s):
                continue
            if s.execute(update(m.Run).where(m.Run.id == run.id, m.Run.closed.is_(False))
                         .values(closed=True)).rowcount != 1:
                continue  # another diagnoser closed it
            if run.machine_id not in modelled:
                modelled[run.machine_id] = default_rig is not None or s.execute(
                    select(m.MachineModel.id).where(m.MachineModel.machine_id == run.machine_id,
                                                    m.MachineModel.active.is_(True)).limit(1)).first() is not None
            queued = modelled[run.machine_id] and queue.enqueue(s, run.id, run.machine_id, now=now)
            out.append(Closed(run.id, run.machine_id, bool(queued)))
        s.commit()
    return out
