"""The worker archives over real Zenoh (loopback), on SQLite and PostgreSQL, through both sinks:
every stored window of a transient has its samples, bit-identical to what the edge sent; steady
windows one in N per point (by seq and the point's phase); a resend archives nothing twice; ``--no-archive`` stores none."""
from __future__ import annotations

import numpy as np
import pytest
import zenoh
from sqlalchemy import select

from schemas import keys
from schemas.wire import TransientState, WindowHeader, encode_window
from service.ident import IdentConfig
from service.store import models as m
from service.store.archive import run_record, window_samples
from service.worker import Worker, worker_path
from service.worker.archive import ArchivePolicy, Archiver
from service.worker.decimate import phase
from tests.helpers.wait import wait_until
from tests.store.archive_helpers import edge_windows

IDENT = IdentConfig(order=2, harmonics=2, forgetting=0.99)
STEADY_EVERY = 3


def _traffic() -> list[tuple[WindowHeader, np.ndarray]]:
    """A simulated startup as the edge publishes it, then 7 steady windows of the same point."""
    run = edge_windows("startup", seconds=10.0)
    last_h, last_x = run[-1]
    steady = []
    for k in range(1, 8):
        seq = last_h.seq + k
        h = last_h.model_copy(update=dict(seq=seq, t0_ns=last_h.t0_ns + k * 10**9, state=TransientState.steady,
                                          run_id=None))
        steady.append((h, (last_x * np.float32(1 + 0.01 * k)).astype("<f4")))
    return run + steady


def _publish(bus, frames: list[bytes], worker: Worker) -> None:
    _, edge = bus
    pub = edge.declare_publisher(keys.window_key("s1", "m1", "p1"), congestion_control=zenoh.CongestionControl.BLOCK)
    assert wait_until(lambda: pub.matching_status.matching, 60), "the worker's subscription never arrived"
    for f in frames:
        pub.put(f)
    n = len(frames)
    assert wait_until(lambda: worker.stats.stored + worker.stats.duplicates >= n, 60), worker.stats
    assert worker.wait_idle()
    pub.undeclare()


@pytest.mark.parametrize("path", ["fast", "legacy"])
def test_every_stored_transient_window_has_its_samples_bit_identical(bus, db, path):
    traffic = _traffic()
    frames = [encode_window(h, x) for h, x in traffic]
    frames.insert(5, frames[2])  # a resend: stored and archived once
    hub, _ = bus
    archiver = Archiver(ArchivePolicy(steady_every=STEADY_EVERY))
    worker = Worker(hub, ident=IDENT, **worker_path(path, db, archiver)).start()
    try:
        _publish(bus, frames, worker)
    finally:
        worker.stop()
    assert worker.stats.failed == 0 and worker.stats.stored == len(traffic)
    sent = {h.seq: (h, x) for h, x in traffic}
    with db() as s:
        windows = s.scalars(select(m.Window).order_by(m.Window.seq)).all()
        archived = {r.window_id: r for r in s.scalars(select(m.WindowSamples))}
        assert [w.seq for w in windows] == sorted(sent)
        for w in windows:
            h, x = sent[w.seq]
            transient = h.run_id is not None or h.state in (TransientState.startup, TransientState.coastdown)
            if transient or (w.seq + phase("s1", "m1", "p1", STEADY_EVERY)) % STEADY_EVERY == 0:
                block = window_samples(s, w.id)
                assert block.samples.tobytes() == x.tobytes(), f"seq {w.seq}: samples differ from what was sent"
                assert block.kind == ("transient" if transient else "steady")
                assert archived[w.id].run_id == w.run_id
            else:
                assert w.id not in archived, f"steady seq {w.seq} archived"
        assert archiver.written == len(archived)
        run_ids = {w.run_id for w in windows if w.run_id is not None}
        assert len(run_ids) == 1
        rec = run_record(s, run_ids.pop())
    run = [x for h, x in traffic if h.run_id is not None]
    assert np.array_equal(rec.x, np.hstack(run)[0].astype(float))
    assert not np.isnan(rec.x).any() and rec.key.sum() > 5


def test_no_archive_stores_windows_without_samples(bus, db):
    traffic = _traffic()[:4]
    hub, _ = bus
    worker = Worker(hub, ident=IDENT, **worker_path("fast", db, archive=False)).start()
    try:
        _publish(bus, [encode_window(h, x) for h, x in traffic], worker)
    finally:
        worker.stop()
    with db() as s:
        assert len(s.scalars(select(m.Window.id)).all()) == 4
        assert s.scalars(select(m.WindowSamples.id)).all() == []


def test_a_failing_archive_fails_the_window_which_stays_unacknowledged(db):
    """Window and samples are one transaction: when archiving raises, neither is stored."""
    from service.worker import BatchedSink

    class Broken(Archiver):
        def store(self, session, items, ids=None):
            raise RuntimeError("disk full")

    class NullBus:
        def declare_publisher(self, key, **_):
            class _P:
                def put(self, payload) -> None:
                    pass
            return _P()

    h, x = _traffic()[0]
    w = Worker(NullBus(), BatchedSink(db, Broken()), ident=IDENT)
    assert w.process(encode_window(h, x)) is None and w.stats.failed == 1
    with db() as s:
        assert s.scalars(select(m.Window.id)).all() == []
