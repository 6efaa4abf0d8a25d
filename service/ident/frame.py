"""Wire windows in, pole frames out: :func:`identify_frame`, the one frame identifier of the worker
and of the edge-side identifier (``polewatch edge --identify``), and :func:`identify_frames`, the same
for a batch (stacked across points, :func:`service.ident.many.identify_many`).

Each displacement channel (unit ``"m"``) of a window is identified; the ``angle`` channel, when the
configuration asks for harmonics, is the shaft angle of the ARX regressors. A window whose quality
is not OK (:func:`schemas.wire.quality_ok`) or that has no displacement channel is not identified:
its frames carry no poles (order 0).

The carry / reset rule (one rule, for both callers; ``carries`` maps a point to its
:class:`PointCarry`):

1. a window *continues* its point's carried RLS state when it is the next one in sequence
   (``seq == carried seq + 1``) and, with ``config.reset_on_transient``, belongs to the same run
   (``run_id``); otherwise it starts from a fresh state;
2. only a window past the carried one (``seq >`` carried seq, or the point's first) replaces the
   carried state; a replayed or out-of-order window is identified from a fresh state and leaves the
   carried one alone;
3. a window that is not identified (not OK, no displacement channel) leaves the carried state
   alone, so the window after it, no longer next in sequence, starts fresh.

Why this rule: a gap in the sequence means samples the statistics never saw (the lag history and
the recursive estimate would straddle it), and a new run (startup / coastdown) is a new
experiment when the configuration says so. Starting fresh is numerically the same as resetting the
statistics and the mode trackers in place (what the edge did before, via ``transient_start``), and
it is what the worker stores, so the worker's figures are unchanged. Rule 2 keeps a resend from
the edge's store-and-forward buffer (an old seq) from rewinding a point that has moved on (the
edge's previous identifier replaced its state with any window; its seqs only ever grow, so nothing
changes there). tests/ident/test_frame.py holds the rule; tests/worker hold the batched path equal
to the per-frame one.
"""
from __future__ import annotations

from collections.abc import MutableMapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from schemas.poles import PoleFrame
from schemas.wire import WindowHeader
from service.ident.core import ChannelEstimate, IdentConfig, IdentState, identify_window
from service.ident.many import identify_many

__all__ = ["DISPLACEMENT_UNITS", "ANGLE_CHANNEL", "PointKey", "PointCarry", "FrameJob", "continues", "frame_job",
           "frame_result", "identify_frame", "identify_frames", "identify_each", "point_key"]

DISPLACEMENT_UNITS = frozenset({"m"})
ANGLE_CHANNEL = "angle"

PointKey = tuple[str, str, str, int]   # (site, machine, point, epoch): a new edge buffer starts afresh


@dataclass
class PointCarry:
    """What the next window of a point may continue: the last identified window's seq and run and
    the identification state it left."""

    seq: int
    run_id: str | None
    state: IdentState


@dataclass
class FrameJob:
    """A window to identify: displacement ``y (C, N)`` [m], angle ``(N,)`` [rad] or None, the state
    it continues (None: fresh) and which header channels the rows of ``y`` are."""

    header: WindowHeader
    y: np.ndarray
    angle: np.ndarray | None
    state: IdentState | None
    channels: list[int]


def point_key(header: WindowHeader) -> PointKey:
    return header.site, header.machine, header.point, header.epoch


def continues(carry: PointCarry | None, header: WindowHeader, config: IdentConfig) -> bool:
    """Rule 1: the window is the next in sequence of the carried one (and of the same run when
    ``config.reset_on_transient``)."""
    if carry is None or header.seq != carry.seq + 1:
        return False
    return not (config.reset_on_transient and header.run_id != carry.run_id)


def _frames(header: WindowHeader, channels: list[int], estimates: Sequence[ChannelEstimate] | None) -> list[PoleFrame]:
    base: dict[str, Any] = dict(site=header.site, machine=header.machine, point=header.point, seq=header.seq,
                t0_ns=header.t0_ns, t1_ns=header.t1_ns, speed_rpm=header.speed_rpm, state=header.state,
                quality=header.quality)
    if estimates is None:
        return [PoleFrame(channel=header.channels[i], order=0, poles=[], **base) for i in channels]
    return [PoleFrame(channel=header.channels[i], order=e.order, poles=e.poles if e.ok else [], **base)
            for i, e in zip(channels, estimates)]


def frame_job(header: WindowHeader, samples: np.ndarray, config: IdentConfig,
              carries: MutableMapping[PointKey, PointCarry]) -> FrameJob | list[PoleFrame]:
    """The :class:`FrameJob` of a window, or its (pole-less) frames when it is not identified."""
    channels = [i for i, u in enumerate(header.units) if u in DISPLACEMENT_UNITS]
    if not channels or not header.ok:
        return _frames(header, channels, None)
    angle = None
    if ANGLE_CHANNEL in header.channels and config.harmonics > 0:
        angle = samples[header.channels.index(ANGLE_CHANNEL)].astype(np.float64)
    carry = carries.get(point_key(header))
    state = carry.state if carry is not None and continues(carry, header, config) else None
    return FrameJob(header, samples[channels].astype(np.float64), angle, state, channels)


def frame_result(job: FrameJob, estimates: Sequence[ChannelEstimate], state: IdentState,
                 carries: MutableMapping[PointKey, PointCarry]) -> list[PoleFrame]:
    """Keep ``state`` for the point (rule 2) and build the window's pole frames."""
    h = job.header
    key = point_key(h)
    carry = carries.get(key)
    if carry is None or h.seq > carry.seq:
        carries[key] = PointCarry(h.seq, h.run_id, state)
    return _frames(h, job.channels, estimates)


def identify_frame(header: WindowHeader, samples: np.ndarray, config: IdentConfig,
                   carries: MutableMapping[PointKey, PointCarry]) -> list[PoleFrame]:
    """Pole frames (one per displacement channel) of one decoded window; ``carries`` (per point,
    updated) holds what later windows continue. Raises ValueError only for samples that do not
    match the header (see :func:`service.ident.identify_window`)."""
    job = frame_job(header, samples, config, carries)
    if not isinstance(job, FrameJob):
        return job
    estimates, state = identify_window(job.y, header.fs, angle=job.angle, config=config, state=job.state)
    return frame_result(job, estimates, state, carries)


def identify_each(windows: Sequence[tuple[WindowHeader, np.ndarray]], config: IdentConfig,
                  carries: MutableMapping[PointKey, PointCarry]) -> list[list[PoleFrame]]:
    """:func:`identify_frame` window after window (the reference for :func:`identify_frames`)."""
    return [identify_frame(h, s, config, carries) for h, s in windows]


def identify_frames(windows: Sequence[tuple[WindowHeader, np.ndarray]], config: IdentConfig,
                    carries: MutableMapping[PointKey, PointCarry]) -> list[list[PoleFrame]]:
    """:func:`identify_each`, with the windows of different points identified together
    (:func:`service.ident.many.identify_many`), in waves that hold at most one window per point, so
    a point's second window in the batch starts from the state its first one left: the same state
    decisions, in the same order, and the same numbers as window after window."""
    out: list[list[PoleFrame]] = [[] for _ in windows]
    waves: dict[int, list[int]] = {}
    last_wave: dict[PointKey, int] = {}
    for i, (header, _) in enumerate(windows):
        key = point_key(header)
        w = last_wave[key] = last_wave.get(key, -1) + 1
        waves.setdefault(w, []).append(i)
    for w in sorted(waves):
        jobs: list[tuple[int, FrameJob]] = []
        for i in waves[w]:
            job = frame_job(*windows[i], config, carries)
            if isinstance(job, FrameJob):
                jobs.append((i, job))
            else:
                out[i] = job
        results = identify_many([(j.y, j.header.fs, j.angle, j.state) for _, j in jobs], config)
        for (i, job), (estimates, state) in zip(jobs, results):
            out[i] = frame_result(job, estimates, state, carries)
    return out
