"""The edge agent: source -> pipeline -> store-and-forward publisher, with presence and optional
edge-side identification.

:class:`Agent` wires the pure :class:`edge.pipeline.Frontend` to a :class:`edge.publisher.Publisher`
on an open Zenoh session and holds the liveliness token while it runs. With an ``identifier``
(a callable ``(header, samples) -> list[PoleFrame]``, built at the composition root from
``service.ident``, which the edge does not import) it also publishes pole frames on
``pw/<site>/<machine>/<point>/poles``; with ``poles_only`` it publishes *only* those, for a thin link
(pole frames are small JSON and best effort: nobody acknowledges them, so they bypass the buffer).
"""
from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import zenoh

from edge.buffer import Buffer
from edge.capture import CaptureConfig
from edge.pipeline import Draft, Frontend
from edge.presence import declare_presence
from edge.publisher import Publisher
from edge.sources.base import Source, paced
from edge.windowing import QualityConfig
from schemas import keys
from schemas.poles import PoleFrame
from schemas.wire import WindowHeader

log = logging.getLogger("polewatch.edge.agent")

Identifier = Callable[[WindowHeader, np.ndarray], list[PoleFrame]]


@dataclass
class AgentConfig:
    site: str
    machine: str
    point: str = "p1"
    size: int = 512
    hop: int | None = None
    rate: float = 1.0  # 1 real time, 0 as fast as possible
    keyphasor: dict = field(default_factory=dict)  # Keyphasor keyword arguments
    capture: CaptureConfig = field(default_factory=CaptureConfig)
    quality: QualityConfig = field(default_factory=QualityConfig)
    ack_timeout: float = 3.0
    replay_batch: int = 64
    probe_every: float = 1.0
    tick_every: float = 0.1  # [s] between replay ticks
    drain_timeout: float = 30.0  # [s] after the source ends, wait this long for acks
    poles_only: bool = False
    start_ns: int | None = None  # UTC ns of the first sample; None: now

    def __post_init__(self) -> None:
        for kind in ("site", "machine", "point"):
            keys.check_name(kind, getattr(self, kind))


@dataclass
class AgentResult:
    windows: int  # windows cut
    kept: int  # windows the capture kept
    published: int
    replayed: int
    unacked: int  # still in the buffer at the end
    evicted: int
    poles: int
    first_seq: int | None
    last_seq: int | None


class Agent:
    def __init__(self, source: Source, session: zenoh.Session, config: AgentConfig, buffer: Buffer | None = None,
                 identifier: Identifier | None = None):
        self.source = source
        self.session = session
        self.config = c = config
        self.buffer = buffer if buffer is not None else Buffer()
        self.identifier = identifier
        if c.poles_only and identifier is None:
            raise ValueError("poles_only needs an identifier (edge-side identification)")
        self.frontend = Frontend(source.fs, machine=c.machine, start_ns=time.time_ns() if c.start_ns is None else c.start_ns,
                                 size=c.size, hop=c.hop, keyphasor=c.keyphasor, capture=c.capture, quality=c.quality)
        self.publisher = Publisher(session, c.site, c.machine, self.buffer, ack_timeout=c.ack_timeout,
                                   replay_batch=c.replay_batch, probe_every=c.probe_every)
        self._poles_pub = None
        self.poles = 0
        self.first_seq: int | None = None
        self.last_seq: int | None = None
        self._token = None
        self._next_tick = 0.0

    # -- per chunk ---------------------------------------------------------------------------
    def _handle(self, drafts: list[Draft]) -> None:
        """Publish the kept windows of one chunk (one buffer transaction), then identify them."""
        kept = [d for d in drafts if d.keep]
        if not kept:
            return
        c = self.config
        if c.poles_only:  # no window frames: the pole frames still get gapless, persistent seqs
            seqs = [self.buffer.next_seq(c.point) for _ in kept]
        else:
            seqs = self.publisher.publish_many(c.point, [(d.wire_fields(), d.samples) for d in kept])
        self.first_seq = seqs[0] if self.first_seq is None else self.first_seq
        self.last_seq = seqs[-1]
        if self.identifier is not None:
            for d, seq in zip(kept, seqs):
                self._identify(d, seq)

    def _identify(self, d: Draft, seq: int) -> None:
        c = self.config
        header = WindowHeader(**d.header_fields(c.site, c.machine, c.point, seq))
        try:
            frames = self.identifier(header, d.samples)
        except Exception as exc:  # noqa: BLE001 (identification is optional at the edge; the data path must go on)
            log.warning("edge identification failed for seq %d: %s", seq, exc)
            return
        if self._poles_pub is None:
            self._poles_pub = self.session.declare_publisher(keys.poles_key(c.site, c.machine, c.point),
                                                             congestion_control=zenoh.CongestionControl.BLOCK)
        for f in frames:
            self._poles_pub.put(f.model_dump_json())
            self.poles += 1

    def _maybe_tick(self) -> None:
        now = time.monotonic()
        if now >= self._next_tick:
            self._next_tick = now + self.config.tick_every
            self.publisher.tick()

    # -- run ---------------------------------------------------------------------------------
    def run(self, stop: threading.Event | None = None) -> AgentResult:
        """Run the source to its end (or until ``stop`` is set), then drain the buffer."""
        stop = stop or threading.Event()
        c = self.config
        self._token = declare_presence(self.session, c.site, c.machine)
        try:
            for chunk in paced(self.source.chunks(), self.source.fs, c.rate):
                self._handle(self.frontend.feed(chunk))
                self._maybe_tick()
                if stop.is_set():
                    break
            else:
                self._handle(self.frontend.flush())
            self.drain(c.drain_timeout)  # re-read: a signal may have shortened it
        finally:
            self._token.undeclare()
            self._token = None
        return self.result()

    def drain(self, timeout: float) -> bool:
        """Keep replaying until every window is acknowledged or ``timeout`` s pass; True if empty."""
        if self.config.poles_only:
            return True
        deadline = time.monotonic() + timeout
        while self.buffer.frames and time.monotonic() < deadline:
            self.publisher.tick()
            time.sleep(min(self.config.tick_every, 0.05))
        if self.buffer.frames:
            log.warning("%d window(s) still unacknowledged in the buffer %s; they are sent on the next start",
                        self.buffer.frames, self.buffer.path)
        return self.buffer.frames == 0

    def result(self) -> AgentResult:
        s = self.publisher.stats
        return AgentResult(self.frontend.windows, self.frontend.kept, s.published, s.replayed, self.buffer.frames,
                           self.buffer.evicted, self.poles, self.first_seq, self.last_seq)

    def close(self) -> None:
        self.publisher.close()
        if self._poles_pub is not None:
            self._poles_pub.undeclare()
