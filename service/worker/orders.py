"""The worker's order-tracking hook (issue #16): the 1X and 2X vectors of every new window with an
``angle`` channel, written in the window's own transaction, and the slow-roll runout learned from them.

Both sinks call :func:`write_orders` right after their windows are saved, with the new windows only
(a resend writes nothing twice). Per window and displacement channel (unit ``m``) the vectors of
:func:`service.ident.synchronous.synchronous` go into ``window_orders`` with the window's machine,
point, run, time and speed; a quality-flagged window's rows say ``ok=False`` (kept for inspection,
left out of Bode series by default and never learned as runout). A window with fewer than 2 known
turns (stopped, no keyphasor) gets no rows: there is no order component to store.

The window ids and run ids are read back with one ``SELECT`` per batch (the writers do not return
them). The fit is batched over the windows of a transaction (:func:`batch_rows`): per-call numpy
overhead, not arithmetic, is what a per-window fit would cost (bench/worker.py, docs/api.md).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from sqlalchemy import select, tuple_
from sqlalchemy.orm import Session

from schemas.orders import SLOW_ROLL_RPM
from schemas.wire import WindowHeader
from service.ident.synchronous import ORDERS, synchronous, synchronous_batch
from service.store import models as m
from service.store.orders import RUNOUT_CAP, insert_order_rows, learn_from_rows

__all__ = ["OrdersConfig", "NewWindow", "order_rows", "batch_rows", "write_orders"]

# (header, samples (channels, n) or None, machine_id, point_id) of one window just stored
NewWindow = tuple[WindowHeader, "np.ndarray | None", int, int]


@dataclass(frozen=True)
class OrdersConfig:
    orders: tuple[int, ...] = ORDERS
    slow_roll_rpm: tuple[float, float] = SLOW_ROLL_RPM   # runout is learned from OK windows in this band
    runout_cap: int = RUNOUT_CAP
    learn: bool = True


DEFAULT = OrdersConfig()
CHUNK = 16  # windows per synchronous_batch call: fixed costs amortised, arrays still in cache (measured)


def _layout(header: WindowHeader) -> tuple[list[int], int] | None:
    """(displacement channel indices, angle index) of a window, None without an angle or probes."""
    if "angle" not in header.channels:
        return None
    chans = [i for i, (c, u) in enumerate(zip(header.channels, header.units)) if u == "m" and c != "angle"]
    return (chans, header.channels.index("angle")) if chans else None


def _rows(header: WindowHeader, names: list[str], ids: tuple[int, int, int, int | None], orders: tuple[int, ...],
          H: np.ndarray, sd: np.ndarray, valid: np.ndarray, phase: np.ndarray, phase_sd: np.ndarray) -> list[dict]:
    """Rows of one window from its (C, K) arrays; ids = (window_id, machine_id, point_id, run_id)."""
    wid, mid, pid, rid = ids
    ok, t_ns, rpm = header.ok, header.t0_ns, header.speed_rpm
    # plain Python floats, converted once per array (numpy scalars one by one cost more than the fit)
    re, im, amp = H.real.tolist(), H.imag.tolist(), np.abs(H).tolist()
    ph, sdl, psd, vl = phase.tolist(), sd.tolist(), phase_sd.tolist(), valid.tolist()
    rows = []
    for c, name in enumerate(names):
        for j, k in enumerate(orders):
            if vl[c][j]:
                rows.append(dict(window_id=wid, machine_id=mid, point_id=pid, run_id=rid, t_ns=t_ns, speed_rpm=rpm,
                                 ok=ok, channel=name, order_n=k, re=re[c][j], im=im[c][j], amp_m=amp[c][j],
                                 phase_rad=ph[c][j], amp_sd=sdl[c][j], phase_sd=psd[c][j]))
    return rows


def order_rows(header: WindowHeader, samples: np.ndarray, window_id: int, machine_id: int, point_id: int,
               run_id: int | None, orders: tuple[int, ...] = ORDERS) -> list[dict]:
    """The ``window_orders`` rows of one window (none without an angle channel or turns)."""
    return batch_rows([(header, samples, (window_id, machine_id, point_id, run_id))], orders)


def batch_rows(windows: Sequence[tuple[WindowHeader, np.ndarray, tuple[int, int, int, int | None]]],
               orders: tuple[int, ...] = ORDERS) -> list[dict]:
    """The rows of many windows: those with the same layout, fs and size and no NaN are fitted in
    one :func:`synchronous_batch` call (the cost is per call, not per window); the rest one by one."""
    groups: dict[tuple, list[int]] = {}
    single: list[int] = []
    for i, (header, samples, _) in enumerate(windows):
        lay = _layout(header)
        if lay is None:
            continue
        if np.isfinite(samples).all():
            groups.setdefault((tuple(lay[0]), lay[1], header.fs, header.n), []).append(i)
        else:
            single.append(i)
    rows: list[dict] = []
    chunks = [(key, idx[i:i + CHUNK]) for key, idx in groups.items() for i in range(0, len(idx), CHUNK)]
    for (chans, ang, fs, _), idx in chunks:
        blk = np.stack([windows[i][1] for i in idx])
        bv = synchronous_batch(blk[:, list(chans)], blk[:, ang], fs, orders)
        phase, phase_sd = bv.phase, bv.phase_sd
        for b, i in enumerate(idx):
            if bv.has[b]:
                header, _, ids = windows[i]
                names = [header.channels[c] for c in chans]
                rows += _rows(header, names, ids, bv.orders, bv.H[b], bv.sd[b], bv.valid[b], phase[b], phase_sd[b])
    for i in single:
        header, samples, ids = windows[i]
        lay = _layout(header)
        assert lay is not None
        ov = synchronous(samples[lay[0]], samples[lay[1]], header.fs, orders)
        if ov is not None:
            rows += _rows(header, [header.channels[c] for c in lay[0]], ids, ov.orders, ov.H, ov.sd, ov.valid,
                          ov.phase, ov.phase_sd)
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
    windows = []
    for header, samples, mid, pid in todo:
        got = ids.get((pid, header.epoch, header.seq))
        if got is None or samples is None:  # not ours to write (cannot happen for a window stored here)
            continue
        windows.append((header, samples, (got[0], mid, pid, got[1])))
    rows = batch_rows(windows, config.orders)
    insert_order_rows(session, rows)
    if config.learn:
        learn_from_rows(session, rows, config.slow_roll_rpm, config.runout_cap)
    return len(rows)
