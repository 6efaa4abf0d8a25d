"""The worker's order-tracking hook (issue #16): the 1X and 2X vectors of every new window with an
``angle`` channel, written in the window's own transaction, and the slow-roll runout learned from them.

Both sinks call :func:`write_orders` right after their windows are saved, with the new windows only
(a resend writes nothing twice). Per window and displacement channel (unit ``m``) the vectors of
:func:`service.ident.synchronous.synchronous` go into ``window_orders`` with the window's machine,
point, run, time and speed; a quality-flagged window's rows say ``ok=False`` (kept for inspection,
left out of Bode series by default and never learned as runout). A window with fewer than 2 known
turns (stopped, no keyphasor) gets no rows: there is no order component to store.

The window ids and run ids are read back with one ``SELECT`` per batch (the writers do not return
them); the fit itself costs ~0.1 ms per window (bench/worker.py, docs/api.md).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from sqlalchemy import select, tuple_
from sqlalchemy.orm import Session

from schemas.orders import SLOW_ROLL_RPM
from schemas.wire import WindowHeader
from service.ident.synchronous import ORDERS, synchronous
from service.store import models as m
from service.store.orders import RUNOUT_CAP, insert_order_rows, learn_from_rows

__all__ = ["OrdersConfig", "NewWindow", "order_rows", "write_orders"]

# (header, samples (channels, n) or None, machine_id, point_id) of one window just stored
NewWindow = tuple[WindowHeader, "np.ndarray | None", int, int]


@dataclass(frozen=True)
class OrdersConfig:
    orders: tuple[int, ...] = ORDERS
    slow_roll_rpm: tuple[float, float] = SLOW_ROLL_RPM   # runout is learned from OK windows in this band
    runout_cap: int = RUNOUT_CAP
    learn: bool = True


DEFAULT = OrdersConfig()


def order_rows(header: WindowHeader, samples: np.ndarray, window_id: int, machine_id: int, point_id: int,
               run_id: int | None, orders: tuple[int, ...] = ORDERS) -> list[dict]:
    """The ``window_orders`` rows of one window (none without an angle channel or turns)."""
    if "angle" not in header.channels:
        return []
    chans = [i for i, (c, u) in enumerate(zip(header.channels, header.units)) if u == "m" and c != "angle"]
    if not chans:
        return []
    ov = synchronous(samples[chans], samples[header.channels.index("angle")], header.fs, orders)
    if ov is None:
        return []
    amp, phase, phase_sd = ov.amp, ov.phase, ov.phase_sd
    rows = []
    for c, i in enumerate(chans):
        for j, k in enumerate(ov.orders):
            if not ov.valid[c, j]:
                continue
            h = ov.H[c, j]
            rows.append(dict(window_id=window_id, machine_id=machine_id, point_id=point_id, run_id=run_id,
                             t_ns=header.t0_ns, speed_rpm=header.speed_rpm, ok=header.ok,
                             channel=header.channels[i], order_n=k, re=float(h.real), im=float(h.imag),
                             amp_m=float(amp[c, j]), phase_rad=float(phase[c, j]), amp_sd=float(ov.sd[c, j]),
                             phase_sd=float(phase_sd[c, j])))
    return rows


def _stored_ids(session: Session, new: Sequence[NewWindow]) -> dict[tuple[int, int, int], tuple[int, int | None]]:
    """(point_id, epoch, seq) -> (window id, run id) of the windows just stored, one SELECT."""
    keys = sorted({(pid, h.epoch, h.seq) for h, _, _, pid in new})
    W = m.Window
    q = select(W.point_id, W.epoch, W.seq, W.id, W.run_id).where(tuple_(W.point_id, W.epoch, W.seq).in_(keys))
    return {(p, e, s): (wid, rid) for p, e, s, wid, rid in session.execute(q)}


def write_orders(session: Session, new: Sequence[NewWindow], config: OrdersConfig = DEFAULT) -> int:
    """Order rows of the new windows that carry an angle channel and their samples, in the
    caller's transaction, and the learned runout updated from them. Returns the rows written."""
    todo = [w for w in new if w[1] is not None and "angle" in w[0].channels]
    if not todo:
        return 0
    ids = _stored_ids(session, todo)
    rows: list[dict] = []
    for header, samples, mid, pid in todo:
        got = ids.get((pid, header.epoch, header.seq))
        if got is None:  # not ours to write (cannot happen for a window this transaction stored)
            continue
        assert samples is not None
        rows += order_rows(header, samples, got[0], mid, pid, got[1], config.orders)
    insert_order_rows(session, rows)
    if config.learn:
        learn_from_rows(session, rows, config.slow_roll_rpm, config.runout_cap)
    return len(rows)
