"""The worker's order-tracking hook (issue #16): the 1X and 2X vectors of every new window with an
``angle`` channel, written in the window's own transaction, and the slow-roll runout learned from them.

Both sinks call :func:`write_orders` right after their windows are saved, with the new windows only
(a resend writes nothing twice). Per window and displacement channel (unit ``m``) the vectors of
:func:`service.ident.synchronous.synchronous` go into ``window_orders`` with the window's machine,
point, run, time and speed; a quality-flagged window's rows say ``ok=False`` (kept for inspection,
left out of Bode series by default and never learned as runout). A window with fewer than 2 known
turns (stopped, no keyphasor) gets no rows: there is no order component to store.

Which windows: every window of a startup or coastdown (state, or a run_id: what Bode, polar and
runout are made from), and one steady window in ``steady_every`` per point (default 10: a 1X/2X
trend point every 10 s at 1 s windows; the points out of phase, see
:mod:`service.worker.decimate`). Four rows for every steady window of 1000 machines were the
largest new store cost of #16 in the cluster bench (docs/worker-throughput.md), for a trend nobody
reads at 1 s resolution.

The rows name their window by (point, epoch, seq); the INSERT takes the window id and run id from
the window row (the writers do not return them). The fit is batched over the windows of a
transaction (:func:`batch_rows`): per-call numpy overhead, not arithmetic, is what a per-window fit
would cost (bench/worker.py, docs/api.md).
"""
from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from sqlalchemy.orm import Session

from schemas.orders import SLOW_ROLL_RPM
from schemas.wire import WindowHeader
from service.ident.synchronous import ORDERS, synchronous, synchronous_batch
from service.store.orders import RUNOUT_CAP, insert_window_order_rows, learn_from_rows
from service.worker.decimate import kept

__all__ = ["OrdersConfig", "NewWindow", "batch_rows", "write_orders"]

log = logging.getLogger("polewatch.worker")

# (header, samples (channels, n) or None, machine_id, point_id) of one window just stored
NewWindow = tuple[WindowHeader, "np.ndarray | None", int, int]


@dataclass(frozen=True)
class OrdersConfig:
    orders: tuple[int, ...] = ORDERS
    slow_roll_rpm: tuple[float, float] = SLOW_ROLL_RPM   # runout is learned from OK windows in this band
    runout_cap: int = RUNOUT_CAP
    learn: bool = True
    steady_every: int = 10  # vectors of one non-transient window in N per point (1: every window; 0: none)

    def __post_init__(self) -> None:
        if self.steady_every < 0:
            raise ValueError(f"steady_every must be >= 0 (0 = no steady windows), not {self.steady_every}")

    def wants(self, header: WindowHeader) -> bool:
        """True for a window whose order vectors are kept (see the module docstring)."""
        if header.transient:
            return True
        return kept(header, self.steady_every)


DEFAULT = OrdersConfig()
CHUNK = 16  # windows per synchronous_batch call: fixed costs amortised, arrays still in cache (measured)


def _layout(header: WindowHeader) -> tuple[list[int], int] | None:
    """(displacement channel indices, angle index) of a window, None without an angle or probes."""
    if "angle" not in header.channels:
        return None
    chans = [i for i, (c, u) in enumerate(zip(header.channels, header.units)) if u == "m" and c != "angle"]
    return (chans, header.channels.index("angle")) if chans else None


def _rows(header: WindowHeader, names: list[str], ids: tuple[int, int], orders: tuple[int, ...],
          H: np.ndarray, sd: np.ndarray, valid: np.ndarray, phase: np.ndarray, phase_sd: np.ndarray) -> list[dict]:
    """Rows of one window from its (C, K) arrays; ids = (machine_id, point_id). The window is named
    by (point_id, epoch, seq): :func:`service.store.orders.insert_window_order_rows` finds its id."""
    mid, pid = ids
    ok, t_ns, rpm, epoch, seq = header.ok, header.t0_ns, header.speed_rpm, header.epoch, header.seq
    # plain Python floats, converted once per array (numpy scalars one by one cost more than the fit)
    re, im, amp = H.real.tolist(), H.imag.tolist(), np.abs(H).tolist()
    ph, sdl, psd, vl = phase.tolist(), sd.tolist(), phase_sd.tolist(), valid.tolist()
    rows = []
    for c, name in enumerate(names):
        for j, k in enumerate(orders):
            if vl[c][j]:
                rows.append(dict(point_id=pid, epoch=epoch, seq=seq, machine_id=mid, t_ns=t_ns, speed_rpm=rpm,
                                 ok=ok, channel=name, order_n=k, re=re[c][j], im=im[c][j], amp_m=amp[c][j],
                                 phase_rad=ph[c][j], amp_sd=sdl[c][j], phase_sd=psd[c][j]))
    return rows


def batch_rows(windows: Sequence[tuple[WindowHeader, np.ndarray, tuple[int, int]]],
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
        try:
            bv = synchronous_batch(blk[:, list(chans)], blk[:, ang], fs, orders)
        except Exception:  # noqa: BLE001 (a fit never costs a window its storage: try them one by one)
            single += idx
            continue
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
        try:
            ov = synchronous(samples[lay[0]], samples[lay[1]], header.fs, orders)
        except Exception as exc:  # noqa: BLE001 (the window is stored without order vectors, and that is said)
            log.warning("no order vectors for %s/%s/%s seq %d: %s", header.site, header.machine, header.point,
                        header.seq, exc)
            continue
        if ov is not None:
            rows += _rows(header, [header.channels[c] for c in lay[0]], ids, ov.orders, ov.H, ov.sd, ov.valid,
                          ov.phase, ov.phase_sd)
    return rows


def write_orders(session: Session, new: Sequence[NewWindow], config: OrdersConfig = DEFAULT) -> int:
    """Order rows of the new windows that carry an angle channel and their samples, in the
    caller's transaction, and the learned runout updated from them. Returns the rows written."""
    windows = [(h, samples, (mid, pid)) for h, samples, mid, pid in new
               if samples is not None and "angle" in h.channels and config.wants(h)]
    rows = batch_rows(windows, config.orders)
    insert_window_order_rows(session, rows)
    if config.learn:
        learn_from_rows(session, rows, config.slow_roll_rpm, config.runout_cap)
    return len(rows)
