"""The transient archive (issue #16): the samples of stored windows, compressed losslessly
(:mod:`service.store.archive_codec`), in table ``window_samples`` on SQLite and PostgreSQL alike.

Write side (the worker, in the transaction that stores the windows, so a stored window always
has its samples): :func:`save_samples` with :class:`ArchiveItem` s of windows just stored; it
finds their window ids (and run ids) with one SELECT (:func:`window_ids`) and inserts the rows,
idempotent by window (``ON CONFLICT (window_id) DO NOTHING``). Nothing here commits.

Read side: :func:`window_samples` (one window's block, bit-identical to what the edge sent) and
:func:`run_record` (one point of a run as a uniform record, the ``polewatch identify`` /
``polewatch diagnose --measured`` input: t [s], x, y [m], key, angle [rad]; gaps NaN).
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from schemas.units import DISPLACEMENT_TO_M
from schemas.wire import WindowHeader
from service.store import models as m
from service.store.archive_codec import CODEC, decode, encode
from service.store.sql import cached_insert
from service.store.writes import ensure_point

__all__ = ["ArchiveItem", "WindowBlock", "RunRecord", "save_samples", "window_ids", "window_samples", "run_record",
           "TRANSIENT", "STEADY", "MAX_RECORD_SAMPLES"]

TRANSIENT, STEADY = "transient", "steady"
MAX_RECORD_SAMPLES = 50_000_000  # per channel: a run record beyond this is a mistake (1.4 h at 10 kHz)

Key = tuple[int, int, int]  # (point_id, epoch, seq), the windows' unique key


@dataclass(frozen=True)
class ArchiveItem:
    """A window just stored, whose samples are to be archived. ``point_id`` / ``machine_id`` as the
    worker's id cache knows them; None: looked up by the header's names."""

    header: WindowHeader
    samples: np.ndarray  # float32 (channels, n), as decoded from the wire
    kind: str = TRANSIENT
    point_id: int | None = None
    machine_id: int | None = None


def window_ids(session: Session, keys: Iterable[Key]) -> dict[Key, tuple[int, int | None]]:
    """{(point_id, epoch, seq): (window id, run id)} of the stored windows among ``keys``: one
    SELECT on the unique (point_id, epoch, seq) index, in the caller's transaction."""
    want = set(keys)
    if not want:
        return {}
    W = m.Window.__table__.c
    rows = session.execute(
        select(W.id, W.point_id, W.epoch, W.seq, W.run_id)
        .where(W.point_id.in_({k[0] for k in want}), W.seq.in_({k[2] for k in want})))
    return {(pid, ep, seq): (wid, rid) for wid, pid, ep, seq, rid in rows if (pid, ep, seq) in want}


def _insert(ins):
    # RETURNING yields only the rows ON CONFLICT let in (a replayed window's samples are there already)
    return ins.on_conflict_do_nothing(index_elements=["window_id"]).returning(ins.table.c.window_id)


def save_samples(session: Session, items: Sequence[ArchiveItem]) -> int:
    """Archive the samples of windows stored in this transaction; returns the rows written (a
    window archived before, or not stored, writes nothing). The caller commits."""
    if not items:
        return 0
    ids: list[tuple[int, int]] = []
    for it in items:
        if it.point_id is None or it.machine_id is None:
            _, mid, pid = ensure_point(session, it.header.site, it.header.machine, it.header.point)
            ids.append((mid, pid))
        else:
            ids.append((it.machine_id, it.point_id))
    found = window_ids(session, [(pid, it.header.epoch, it.header.seq) for it, (_, pid) in zip(items, ids)])
    rows: list[dict[str, Any]] = []
    for it, (mid, pid) in zip(items, ids):
        hit = found.get((pid, it.header.epoch, it.header.seq))
        if hit is None:
            continue
        h, block = it.header, np.asarray(it.samples)
        if block.shape != (len(h.channels), h.n):
            raise ValueError(f"samples of {h.site}/{h.machine}/{h.point}#{h.seq} have shape {block.shape}, "
                             f"the header says ({len(h.channels)}, {h.n})")
        rows.append(dict(window_id=hit[0], machine_id=mid, point_id=pid, run_id=hit[1], kind=it.kind, t0_ns=h.t0_ns,
                         fs=h.fs, n=h.n, channels=list(h.channels), units=list(h.units), codec=CODEC,
                         raw_bytes=4 * block.size, data=encode(block)))
    if not rows:
        return 0
    rows.sort(key=lambda r: r["window_id"])  # one lock order for every writer
    return len(session.execute(cached_insert(session, "window_samples", m.WindowSamples.__table__, _insert),
                               rows).all())


@dataclass(frozen=True)
class WindowBlock:
    """One archived window: its samples float32 (channels, n), bit-identical to the wire's."""

    window_id: int
    t0_ns: int
    fs: float  # [Hz]
    channels: list[str]
    units: list[str]
    kind: str
    samples: np.ndarray

    def channel(self, name: str) -> np.ndarray:
        if name not in self.channels:
            raise KeyError(f"window {self.window_id} has no channel {name!r} (it has {self.channels})")
        return self.samples[self.channels.index(name)]


def _block(row: m.WindowSamples) -> WindowBlock:
    return WindowBlock(row.window_id, row.t0_ns, row.fs, list(row.channels), list(row.units), row.kind,
                       decode(row.data, len(row.channels), row.n, row.codec))


def window_samples(session: Session, window_id: int) -> WindowBlock:
    """The archived samples of one window; LookupError naming it when it has none."""
    row = session.scalars(select(m.WindowSamples).where(m.WindowSamples.window_id == window_id)).first()
    if row is None:
        raise LookupError(f"window {window_id} has no archived samples")
    return _block(row)


@dataclass
class RunRecord:
    """One point of a run as a uniform record: ``t`` [s] from the run's first archived sample,
    ``x``, ``y`` [m], ``key`` (keyphasor pulse train: 1 on the sample where the archived angle
    wraps, else 0), ``angle`` [rad] unwrapped, all float64 of one length. Samples between archived
    windows (a window not archived or lost) are NaN in x, y and angle, 0 in key; t stays uniform
    (what ``polewatch diagnose --measured`` wants: a missing stretch is NaN, not a jump in t)."""

    run_id: int
    point: str
    t0_ns: int  # UTC ns of t = 0
    fs: float   # [Hz]
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    key: np.ndarray
    angle: np.ndarray
    window_ids: list[int] = field(default_factory=list)

    def columns(self) -> dict[str, np.ndarray]:
        """The record's columns in the identify / diagnose input order."""
        return {"t": self.t, "x": self.x, "y": self.y, "key": self.key, "angle": self.angle}


def _pick_point(session: Session, run_id: int, point: str | None) -> tuple[int, str]:
    S, P = m.WindowSamples, m.Point
    q = (select(P.id, P.name, func.count(S.id)).join(S, S.point_id == P.id).where(S.run_id == run_id)
         .group_by(P.id, P.name))
    counts = session.execute(q).all()
    if not counts:
        raise LookupError(f"run {run_id} has no archived samples")
    if point is None:  # the point with the most archived windows (then by name)
        pid, name, _ = min(counts, key=lambda r: (-r[2], r[1]))
        return pid, name
    for pid, name, _ in counts:
        if name == point:
            return pid, name
    raise LookupError(f"run {run_id} has no archived samples of point {point!r} "
                      f"(it has {', '.join(sorted(r[1] for r in counts))})")


def _metres(block: WindowBlock, name: str) -> np.ndarray:
    unit = block.units[block.channels.index(name)]
    if unit not in DISPLACEMENT_TO_M:
        raise ValueError(f"window {block.window_id}: channel {name} in unknown unit {unit!r}")
    return block.channel(name).astype(float) * DISPLACEMENT_TO_M[unit]


def run_record(session: Session, run_id: int, point: str | None = None) -> RunRecord:
    """The archived samples of one point of run ``run_id`` (``runs.id``) as a :class:`RunRecord`.

    ``point``: a point name; None takes the point with the most archived windows. LookupError
    naming the run when it has no samples (of that point); ValueError when its windows disagree
    on the sampling rate or lack x / y."""
    pid, name = _pick_point(session, run_id, point)
    rows = session.scalars(select(m.WindowSamples).where(m.WindowSamples.run_id == run_id,
                                                         m.WindowSamples.point_id == pid)
                           .order_by(m.WindowSamples.t0_ns, m.WindowSamples.window_id)).all()
    fs = rows[0].fs
    if any(r.fs != fs for r in rows):
        raise ValueError(f"run {run_id} point {name}: windows at different sampling rates "
                         f"{sorted({r.fs for r in rows})} Hz cannot make one record")
    t0 = rows[0].t0_ns
    starts = [int(round((r.t0_ns - t0) * fs / 1e9)) for r in rows]
    length = max(s + r.n for s, r in zip(starts, rows))
    if length > MAX_RECORD_SAMPLES:
        raise ValueError(f"run {run_id} point {name} spans {length} samples, more than {MAX_RECORD_SAMPLES}")
    x, y, wrapped = (np.full(length, np.nan) for _ in range(3))
    for s, r in zip(starts, rows):
        b = _block(r)
        if "x" not in b.channels or "y" not in b.channels:
            raise ValueError(f"run {run_id} window {b.window_id} has channels {b.channels}, needs x and y")
        # overlapping windows (hop < size) hold the same samples where they overlap
        x[s:s + r.n], y[s:s + r.n] = _metres(b, "x"), _metres(b, "y")
        if "angle" in b.channels:
            wrapped[s:s + r.n] = b.channel("angle")
    return RunRecord(run_id, name, t0, fs, np.arange(length) / fs, x, y, *_key_and_angle(wrapped),
                     window_ids=[r.window_id for r in rows])


def _key_and_angle(wrapped: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(key, unwrapped angle) from the edge's angle, 0 at the keyphasor pulse and wrapped to
    [0, 2 pi): a pulse is where the angle falls by more than pi from one sample to the next (never
    across a gap, where a fall says nothing). Unwrapping runs over the finite samples; across a gap
    the number of turns is unknown, so the unwrapped angle there is only continuous modulo 2 pi."""
    key = np.zeros(wrapped.size)
    angle = np.full(wrapped.size, np.nan)
    fin = np.flatnonzero(np.isfinite(wrapped))
    if fin.size:
        a = wrapped[fin]
        drops = np.flatnonzero((np.diff(a) < -np.pi) & (np.diff(fin) == 1)) + 1
        key[fin[drops]] = 1.0
        angle[fin] = np.unwrap(a)
    return key, angle
