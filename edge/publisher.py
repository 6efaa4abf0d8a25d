"""Lossless window publishing: BLOCK congestion control, seq numbers, store-and-forward replay.

Every window is first appended to the on-disk :class:`edge.buffer.Buffer` (which gives it its seq),
then put on ``pw/<site>/<machine>/<point>/win`` with ``CongestionControl.BLOCK`` and reliable
reliability, so a slow subscriber pushes back instead of dropping. The worker answers each stored
(or duplicate) seq on ``.../ack``; acknowledged windows leave the buffer.

Replay (:meth:`Publisher.tick`, called by the agent's loop): a window not acknowledged
``ack_timeout`` seconds after it was sent is sent again, marked ``Quality.replayed``, and again
after 2, 4, ... 16 x ``ack_timeout`` (exponential back-off, see :mod:`edge.buffer`):

  * link healthy (an ack arrived within ``ack_timeout``): up to ``replay_batch`` windows per tick;
  * outage (no ack for longer): one probe window every ``probe_every`` seconds, so a dead worker
    or router is not flooded; the first ack after the outage makes the link healthy again and the
    backlog follows in batches, oldest first.

The worker drops duplicates by (point, epoch, seq), so sending a window twice is harmless; losing
one is not: windows evicted from a full buffer are logged, counted and announced on ``.../gap``.

Incarnation (issue #18): every header carries the buffer's ``epoch`` (:mod:`schemas.epoch`), so a
new buffer file's seqs never collide with an old one's in the store. An ack deletes a buffered
window only when its key's point, its epoch, the seq and the window digest all match a window this
buffer sent (:meth:`edge.buffer.Buffer.ack_sent`); everything else is counted in
``PublisherStats.acks_ignored`` and deletes nothing.
"""
from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np
import zenoh

from edge.buffer import Buffer, Gap, Pending
from schemas import keys
from schemas.epoch import window_digest
from schemas.wire import AckFrame, GapFrame, Quality, WindowHeader, decode_window, encode_window

log = logging.getLogger("polewatch.edge.publisher")


@dataclass
class PublisherStats:
    published: int = 0  # windows put live
    replayed: int = 0  # windows put again from the buffer
    acked: int = 0  # windows acknowledged (and forgotten)
    acks_received: int = 0
    bad_acks: int = 0
    acks_ignored: int = 0  # ack entries that matched no window this buffer sent (forged, stale, repeated)
    put_errors: int = 0
    evicted: int = 0  # windows lost because the buffer was full
    gaps: list[tuple[str, int, int, str]] = field(default_factory=list)
    last_ack: float | None = None  # time.time() of the last ack

    def as_dict(self) -> dict:
        d = dict(self.__dict__)
        d["gaps"] = len(self.gaps)
        return d


def mark_replayed(frame: bytes) -> bytes:
    """The same window with ``Quality.replayed`` added to its header."""
    header, samples = decode_window(frame)
    if Quality.replayed in header.quality:
        return frame
    return encode_window(header.model_copy(update={"quality": [*header.quality, Quality.replayed]}), samples)


class Publisher:
    def __init__(self, session: zenoh.Session, site: str, machine: str, buffer: Buffer, *, ack_timeout: float = 3.0,
                 replay_batch: int = 64, probe_every: float = 1.0, latency_samples: int = 100_000):
        self.session = session
        self.site = keys.check_name("site", site)
        self.machine = keys.check_name("machine", machine)
        self.buffer = buffer
        self.ack_timeout = float(ack_timeout)
        buffer.retry_after = self.ack_timeout
        self.replay_batch = int(replay_batch)
        self.probe_every = float(probe_every)
        self.stats = PublisherStats()
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._gap_pubs: dict[str, zenoh.Publisher] = {}
        self._sent_at: dict[tuple[str, int], float] = {}  # live sends awaiting their first ack
        self.latencies: deque[float] = deque(maxlen=latency_samples)  # put -> ack [s]
        self._lock = threading.Lock()
        self._last_probe = 0.0
        self._acks: dict[str, list[tuple[int, str]]] = {}  # point -> (seq, digest) of this epoch
        self._pending_acks = 0
        self._ack_sub = session.declare_subscriber(f"{keys.ROOT}/{self.site}/{self.machine}/*/ack", self._on_ack)

    # -- acks (Zenoh thread) ---------------------------------------------------------------------
    def _on_ack(self, sample: zenoh.Sample) -> None:
        # Zenoh thread: note the ack and return; the buffer forgets acked windows in batches in
        # flush_acks() (one SQLite transaction per batch instead of one per window)
        now = time.monotonic()
        try:
            ack = AckFrame.model_validate_json(sample.payload.to_bytes())
        except ValueError as exc:
            self.stats.bad_acks += 1
            log.warning("ignored malformed ack on %s: %s", sample.key_expr, exc)
            return
        key_point = str(sample.key_expr).split("/")[-2]
        if ack.point != key_point or ack.epoch != self.buffer.epoch or len(ack.digests) != len(ack.seqs):
            with self._lock:
                self.stats.acks_ignored += len(ack.seqs)
            return
        with self._lock:
            for s in ack.seqs:
                t = self._sent_at.pop((ack.point, s), None)
                if t is not None:
                    self.latencies.append(now - t)
            self._acks.setdefault(ack.point, []).extend(zip(ack.seqs, ack.digests))
            self._pending_acks += len(ack.seqs)
            self.stats.acks_received += 1
            self.stats.last_ack = time.time()

    def flush_acks(self) -> int:
        """Forget the windows acknowledged since the last call; returns how many left the buffer."""
        with self._lock:
            acks, self._acks, self._pending_acks = self._acks, {}, 0
        removed = 0
        for point, pairs in acks.items():
            n = self.buffer.ack_sent(point, self.buffer.epoch, [s for s, _ in pairs], [d for _, d in pairs])
            removed += n
            self.stats.acks_ignored += len(pairs) - n
        self.stats.acked += removed
        return removed

    # -- sending ---------------------------------------------------------------------------------
    def _pub(self, point: str) -> zenoh.Publisher:
        pub = self._pubs.get(point)
        if pub is None:
            pub = self._pubs[point] = self.session.declare_publisher(
                keys.window_key(self.site, self.machine, keys.check_name("point", point)),
                congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE)
        return pub

    def publish(self, point: str, fields: dict, samples: np.ndarray) -> int:
        """Buffer and send one window; ``fields`` are the WindowHeader fields but seq. Returns the seq."""
        return self.publish_many(point, [(fields, samples)])[0]

    def publish_many(self, point: str, windows: list[tuple[dict, np.ndarray]]) -> list[int]:
        """Buffer several windows in one transaction, then send them in order; returns their seqs.

        A window is on disk before it is on the wire, so a crash never loses a sent-but-unstored one.
        """
        if not windows:
            return []
        pub = self._pub(point)

        epoch = self.buffer.epoch

        def builder(fields: dict, samples: np.ndarray):
            def build(seq: int) -> tuple[bytes, tuple[int, str]]:
                frame = encode_window(WindowHeader(**fields, site=self.site, machine=self.machine, point=point, seq=seq,
                                                   epoch=epoch), samples)
                body = memoryview(frame)[len(frame) - 4 * np.asarray(samples).size:]  # the sample block: digest it, no re-parse
                return frame, (epoch, window_digest(self.site, self.machine, point, epoch, seq, int(fields["t0_ns"]), body))
            return build

        (seqs, frames), gaps = self.buffer.append_many(point, [(int(f["t0_ns"]), builder(f, x)) for f, x in windows])
        for seq, frame in zip(seqs, frames):
            with self._lock:
                self._sent_at[(point, seq)] = time.monotonic()
            self._put(pub, frame, point, seq)
        self.stats.published += len(seqs)
        with self._lock:
            if len(self._sent_at) > 200_000:  # acks that never came (outage): keep the map bounded
                for k in list(self._sent_at)[:100_000]:
                    del self._sent_at[k]
        if gaps:
            self._report(gaps)
        if self._pending_acks >= 256:  # tick() flushes too; this bounds the backlog between ticks
            self.flush_acks()
        return seqs

    def _put(self, pub: zenoh.Publisher, frame: bytes, point: str, seq: int) -> None:
        try:
            pub.put(frame)
        except Exception as exc:  # noqa: BLE001 (the session is failing: the window is safe in the buffer, re-sent later)
            self.stats.put_errors += 1
            log.warning("put of %s seq %d failed (%s); it stays in the buffer", point, seq, exc)

    def _report(self, gaps: list[Gap]) -> None:
        self.stats.evicted = self.buffer.evicted
        for g in gaps:
            self.stats.gaps.append((g.point, g.first_seq, g.last_seq, g.reason))
            pub = self._gap_pubs.get(g.point)
            if pub is None:
                pub = self._gap_pubs[g.point] = self.session.declare_publisher(keys.gap_key(self.site, self.machine, g.point))
            pub.put(GapFrame(point=g.point, first_seq=g.first_seq, last_seq=g.last_seq, reason=g.reason,
                             evicted_total=self.buffer.evicted, epoch=self.buffer.epoch).model_dump_json())
        log.error("GAP: %d window(s) evicted from the full store-and-forward buffer (total %d); seqs %s",
                  len(gaps), self.buffer.evicted, [(g.point, g.first_seq) for g in gaps][:10])

    @property
    def healthy(self) -> bool:
        last = self.stats.last_ack
        return last is not None and time.time() - last < self.ack_timeout

    def tick(self) -> int:
        """Replay what is due (see the module docstring); returns how many windows were sent."""
        self.flush_acks()
        now = time.time()
        if self.healthy:
            limit = self.replay_batch
        elif now - self._last_probe >= self.probe_every:
            limit = 1
        else:
            return 0
        due: list[Pending] = self.buffer.due(now, limit)
        if not due:
            return 0
        if limit == 1:
            self._last_probe = now
        for item in due:
            self._put(self._pub(item.point), mark_replayed(item.frame), item.point, item.seq)
        self.buffer.mark_sent(due)
        self.stats.replayed += len(due)
        return len(due)

    @property
    def unacked(self) -> int:
        return self.buffer.frames

    def close(self) -> None:
        self._ack_sub.undeclare()
        self.flush_acks()
        for p in [*self._pubs.values(), *self._gap_pubs.values()]:
            p.undeclare()
        self._pubs.clear()
        self._gap_pubs.clear()
