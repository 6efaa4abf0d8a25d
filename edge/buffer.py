"""Store-and-forward buffer: every published window is kept on disk until the worker acknowledges it.

One SQLite file (stdlib ``sqlite3``, WAL journal, ``synchronous=NORMAL``: a committed window
survives a crash of the agent; a power cut may lose the last few). Tables:

    frames(point, seq, t0_ns, nbytes, sends, due_at, epoch, digest, frame)   PRIMARY KEY (point, seq)
                                a window is due for re-sending at due_at (time.time());
                                digest: schemas.epoch.window_digest, what an ack must name
    meta(key, value)            'epoch': this buffer's incarnation (issue #18), chosen at random
                                when the file is created (0 for a file from before epochs), so a
                                new buffer's seqs never collide with an old one's in the store
    seqs(point, next_seq)       the next sequence number per point, so a restarted agent
                                continues its numbering instead of colliding with stored windows
    gaps(point, first_seq, last_seq, reason, at)   windows given up on: reported, never silent

Bounded by ``max_bytes`` of frame payload and ``max_frames``: when a new window does not fit, the
*oldest* windows are evicted (the newest data matters most for monitoring), each eviction is logged
at WARNING, counted in :attr:`Buffer.evicted`, and recorded as a gap.

Re-sending backs off: after its k-th send a window is due again ``retry_after * min(2**(k-1), 16)``
seconds later, so a slow worker catching up on a backlog is not buried under duplicates.

Acks (issue #18): :meth:`Buffer.ack_sent` deletes a window only when the ack names this buffer's
epoch, the seq, and the window's digest, and the window has been sent; anything else deletes
nothing (a forged ack, an ack of another incarnation, of a seq never sent).

Thread-safe: Zenoh delivers acks on its own threads, so every call holds one lock.
"""
from __future__ import annotations

import logging
import sqlite3
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from schemas.epoch import frame_identity, new_epoch

log = logging.getLogger("polewatch.edge.buffer")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS frames (
    point TEXT NOT NULL, seq INTEGER NOT NULL, t0_ns INTEGER NOT NULL, nbytes INTEGER NOT NULL,
    sends INTEGER NOT NULL DEFAULT 0, due_at REAL NOT NULL DEFAULT 0,
    epoch INTEGER NOT NULL DEFAULT 0, digest TEXT,
    frame BLOB NOT NULL,  -- last: scans of the small columns never walk the blob's overflow pages
    PRIMARY KEY (point, seq));
CREATE INDEX IF NOT EXISTS ix_frames_t0 ON frames (t0_ns, seq);
CREATE TABLE IF NOT EXISTS seqs (point TEXT PRIMARY KEY, next_seq INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS gaps (point TEXT NOT NULL, first_seq INTEGER NOT NULL, last_seq INTEGER NOT NULL,
    reason TEXT NOT NULL, at REAL NOT NULL);
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
"""


def _identity(frame: bytes) -> tuple[int, str | None]:
    """(epoch, digest) of a buffered frame; (0, None) for bytes that are not a window frame
    (such a row leaves only through :meth:`Buffer.ack`, never through a bus ack)."""
    try:
        return frame_identity(frame)
    except ValueError:
        return 0, None


_UPSERT_SEQ = "INSERT INTO seqs(point, next_seq) VALUES (?, ?) ON CONFLICT(point) DO UPDATE SET next_seq = excluded.next_seq"


@dataclass(frozen=True)
class Pending:
    point: str
    seq: int
    frame: bytes
    sends: int


@dataclass(frozen=True)
class Gap:
    point: str
    first_seq: int
    last_seq: int
    reason: str


class BufferFull(RuntimeError):
    pass


class Buffer:
    """``path`` a file, or ":memory:" (then nothing survives a restart: tests only)."""

    def __init__(self, path: str | Path = ":memory:", *, max_bytes: int = 256 * 1024 * 1024, max_frames: int = 1_000_000,
                 retry_after: float = 3.0):
        if max_bytes <= 0 or max_frames <= 0:
            raise ValueError(f"buffer bounds must be positive (max_bytes {max_bytes}, max_frames {max_frames})")
        self.path = str(path)
        if self.path != ":memory:":
            Path(self.path).parent.mkdir(parents=True, exist_ok=True)
        self.max_bytes, self.max_frames = int(max_bytes), int(max_frames)
        self.retry_after = float(retry_after)  # [s] the publisher sets it to its ack timeout
        self._lock = threading.Lock()
        self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=NORMAL")
        cols = {r[1] for r in self._db.execute("PRAGMA table_info(frames)")}
        if cols and "digest" not in cols:  # a file from before epochs: add the columns, digest its windows
            self._db.execute("ALTER TABLE frames ADD COLUMN epoch INTEGER NOT NULL DEFAULT 0")
            self._db.execute("ALTER TABLE frames ADD COLUMN digest TEXT")
            for point, seq, frame in self._db.execute("SELECT point, seq, frame FROM frames").fetchall():
                self._db.execute("UPDATE frames SET epoch = ?, digest = ? WHERE point = ? AND seq = ?",
                                 (*_identity(bytes(frame)), point, seq))
        self._db.executescript(_SCHEMA)
        self.epoch = self._load_epoch()
        self._bytes, self._frames = self._db.execute("SELECT COALESCE(SUM(nbytes), 0), COUNT(*) FROM frames").fetchone()
        self._next: dict[str, int] = {}  # cache of seqs.next_seq
        self._closed = False
        self.evicted = 0  # windows dropped because the buffer was full (this process)
        self.acked = 0

    def _load_epoch(self) -> int:
        row = self._db.execute("SELECT value FROM meta WHERE key = 'epoch'").fetchone()
        if row is not None:
            return int(row[0])
        # a file that already numbered windows before epochs existed continues as epoch 0 (its
        # seqs go on from where they were); a new file is a new incarnation
        used = self._db.execute("SELECT EXISTS(SELECT 1 FROM seqs) OR EXISTS(SELECT 1 FROM frames)").fetchone()[0]
        epoch = 0 if used else new_epoch()
        self._db.execute("INSERT INTO meta(key, value) VALUES ('epoch', ?)", (str(epoch),))
        return epoch

    # -- sequence numbers --------------------------------------------------------------------------
    def next_seq(self, point: str) -> int:
        """Take the next sequence number of ``point`` (persisted before it is returned)."""
        with self._lock:
            seq = self._next_seq_locked(point)
            self._db.execute(_UPSERT_SEQ, (point, seq + 1))
            self._next[point] = seq + 1
            return seq

    def _next_seq_locked(self, point: str) -> int:
        if point not in self._next:
            row = self._db.execute("SELECT next_seq FROM seqs WHERE point = ?", (point,)).fetchone()
            self._next[point] = row[0] if row else 0
        return self._next[point]

    # -- frames ------------------------------------------------------------------------------------
    def append(self, point: str, t0_ns: int, build) -> tuple[int, bytes, list[Gap]]:
        """Take the next seq of ``point``, ``frame = build(seq)``, keep it: one transaction, so a
        crash can neither reuse a seq nor skip one. Returns (seq, frame, gaps from eviction)."""
        (seq, frame), gaps = self.append_many(point, [(t0_ns, build)])
        return seq[0], frame[0], gaps

    def append_many(self, point: str, items: list[tuple[int, object]]) -> tuple[tuple[list[int], list[bytes]], list[Gap]]:
        """:meth:`append` for several windows ``(t0_ns, build)`` in one transaction (group commit:
        SQLite spends most of its time per commit, not per row)."""
        seqs, frames, gaps = [], [], []
        with self._lock:
            first = self._next_seq_locked(point)
            rows = []
            for k, (t0_ns, build) in enumerate(items):
                built = build(first + k)  # frame bytes, or (frame, (epoch, digest)) from a builder that knows them
                frame, ident = built if isinstance(built, tuple) else (built, None)
                seqs.append(first + k)
                frames.append(frame)
                rows.append((point, first + k, int(t0_ns), frame, ident))
            gaps = self._insert_locked(rows, next_seq=(point, first + len(items)))
            self._next[point] = first + len(items)
        self._warn(gaps)
        return (seqs, frames), gaps

    def put(self, point: str, seq: int, t0_ns: int, frame: bytes, sent: bool = True) -> list[Gap]:
        """Keep ``frame`` (replacing a window of the same seq); evict the oldest if full."""
        with self._lock:
            old = self._db.execute("SELECT nbytes FROM frames WHERE point = ? AND seq = ?", (point, seq)).fetchone()
            if old:  # the same window again: replace, do not count it twice
                self._db.execute("DELETE FROM frames WHERE point = ? AND seq = ?", (point, seq))
                self._bytes -= old[0]
                self._frames -= 1
            gaps = self._insert_locked([(point, seq, int(t0_ns), frame)], sent=sent)
        self._warn(gaps)
        return gaps

    def _insert_locked(self, rows: list[tuple], sent: bool = True, next_seq: tuple[str, int] | None = None) -> list[Gap]:
        size = sum(len(r[3]) for r in rows)
        biggest = max((len(r[3]) for r in rows), default=0)
        if biggest > self.max_bytes or len(rows) > self.max_frames:
            raise BufferFull(f"{len(rows)} window(s) of up to {biggest} bytes do not fit a buffer of {self.max_frames} windows"
                             f" / {self.max_bytes} bytes")
        now = time.time()
        gaps: list[Gap] = []
        self._db.execute("BEGIN")
        try:
            while self._frames and (self._bytes + size > self.max_bytes or self._frames + len(rows) > self.max_frames):
                gaps.append(self._evict_oldest_locked(now))
            self._db.executemany(
                "INSERT INTO frames(point, seq, t0_ns, nbytes, sends, due_at, epoch, digest, frame) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                [(r[0], r[1], r[2], len(r[3]), int(sent), now + self.retry_after if sent else 0.0,
                  *(r[4] if len(r) > 4 and r[4] is not None else _identity(r[3])), r[3]) for r in rows])
            if next_seq is not None:
                self._db.execute(_UPSERT_SEQ, next_seq)
            self._db.execute("COMMIT")
        except BaseException:
            self._db.execute("ROLLBACK")
            self._bytes, self._frames = self._db.execute("SELECT COALESCE(SUM(nbytes), 0), COUNT(*) FROM frames").fetchone()
            self.evicted -= len(gaps)
            raise
        self._bytes += size
        self._frames += len(rows)
        return gaps

    def _warn(self, gaps: list[Gap]) -> None:
        for g in gaps:
            log.warning("store-and-forward buffer FULL (%d windows, %d bytes, limits %d / %d): "
                        "evicted unacknowledged window %s seq %d; it is lost",
                        self._frames, self._bytes, self.max_frames, self.max_bytes, g.point, g.first_seq)

    def _evict_oldest_locked(self, now: float) -> Gap:
        point, seq, nbytes = self._db.execute("SELECT point, seq, nbytes FROM frames ORDER BY t0_ns, seq LIMIT 1").fetchone()
        self._db.execute("DELETE FROM frames WHERE point = ? AND seq = ?", (point, seq))
        self._db.execute("INSERT INTO gaps(point, first_seq, last_seq, reason, at) VALUES (?, ?, ?, 'buffer_full', ?)",
                         (point, seq, seq, now))
        self._bytes -= nbytes
        self._frames -= 1
        self.evicted += 1
        return Gap(point, seq, seq, "buffer_full")

    def ack(self, point: str, seqs: list[int]) -> int:
        """Forget acknowledged windows; returns how many were still here (0 once closed)."""
        if not seqs:
            return 0
        with self._lock:
            if self._closed:  # an ack that raced the shutdown: the window is re-sent next start
                return 0
            removed, freed = 0, 0
            self._db.execute("BEGIN")
            for i in range(0, len(seqs), 500):
                part = [int(s) for s in seqs[i : i + 500]]
                marks = ",".join("?" * len(part))
                deleted = self._db.execute(f"DELETE FROM frames WHERE point = ? AND seq IN ({marks}) RETURNING nbytes",
                                           (point, *part)).fetchall()
                for (nbytes,) in deleted:
                    removed += 1
                    freed += nbytes
            self._db.execute("COMMIT")
            self._frames -= removed
            self._bytes -= freed
            self.acked += removed
            return removed

    def ack_sent(self, point: str, epoch: int, seqs: list[int], digests: list[str]) -> int:
        """Forget the windows an ack from the bus names: only where (epoch, seq, digest) match a
        window of ``point`` that was sent; returns how many left the buffer (0 once closed)."""
        if not seqs or len(digests) != len(seqs):
            return 0
        with self._lock:
            if self._closed:
                return 0
            removed, freed = 0, 0
            self._db.execute("BEGIN")
            for seq, digest in zip(seqs, digests):
                if not (0 <= int(seq) < 2**63 and 0 <= int(epoch) < 2**63):
                    continue  # no such window (and SQLite integers are 64-bit)
                row = self._db.execute(
                    "DELETE FROM frames WHERE point = ? AND seq = ? AND epoch = ? AND digest = ? AND sends > 0 "
                    "RETURNING nbytes", (point, int(seq), int(epoch), str(digest))).fetchone()
                if row is not None:
                    removed += 1
                    freed += row[0]
            self._db.execute("COMMIT")
            self._frames -= removed
            self._bytes -= freed
            self.acked += removed
            return removed

    def due(self, now: float, limit: int) -> list[Pending]:
        """Unacked windows due for re-sending at ``now`` (a time.time()), oldest first."""
        with self._lock:
            rows = self._db.execute(
                "SELECT point, seq, frame, sends FROM frames WHERE due_at <= ? ORDER BY t0_ns, seq LIMIT ?",
                (now, int(limit))).fetchall()
        return [Pending(p, s, bytes(f), n) for p, s, f, n in rows]

    def mark_sent(self, items: list[Pending]) -> None:
        """Count one more send of each item and set when it is due again (exponential back-off)."""
        now = time.time()
        with self._lock:
            self._db.execute("BEGIN")
            self._db.executemany("UPDATE frames SET sends = sends + 1, due_at = ? WHERE point = ? AND seq = ?",
                                 [(now + self.retry_after * min(2 ** p.sends, 16), p.point, p.seq) for p in items])
            self._db.execute("COMMIT")

    def gaps(self) -> list[Gap]:
        with self._lock:
            rows = self._db.execute(
                "SELECT point, first_seq, last_seq, reason FROM gaps ORDER BY at, point, first_seq").fetchall()
        return [Gap(*r) for r in rows]

    def seqs(self, point: str) -> list[int]:
        with self._lock:
            return [r[0] for r in self._db.execute("SELECT seq FROM frames WHERE point = ? ORDER BY seq", (point,))]

    @property
    def frames(self) -> int:
        return self._frames

    @property
    def nbytes(self) -> int:
        return self._bytes

    def close(self) -> None:
        with self._lock:
            if not self._closed:
                self._closed = True
                self._db.close()
