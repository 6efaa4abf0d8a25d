"""Walking skeleton end to end: simulated rotor -> Zenoh (loopback) -> worker -> store."""
from __future__ import annotations

import numpy as np
import pytest
import zenoh
from sqlalchemy import func, select

from schemas import keys
from schemas.wire import TransientState, WindowHeader, encode_window
from service.ident import IdentConfig
from service.physics.jeffcott import Jeffcott, JeffcottStream
from service.store import models
from service.store.db import init_db, make_engine, session_factory
from service.worker import BatchedSink, Worker, worker_path
from tests.edge.conftest import wait_matched
from tests.helpers.wait import wait_until as _wait

FS, N = 512.0, 512


def _constant_speed(rpm: float):
    return lambda t: np.full_like(t, rpm * 2 * np.pi / 60)


def _windows(f_n: float, rpm: float, count: int, seed: int = 3):
    stream = JeffcottStream(Jeffcott(f_n=f_n), FS, speed=_constant_speed(rpm), seed=seed)
    for seq in range(count):
        c = stream.next(N)
        header = WindowHeader(
            site="t", machine="m1", point="p1", seq=seq, t0_ns=1_700_000_000_000_000_000 + int(c["t"][0] * 1e9),
            fs=FS, n=N, channels=["x", "y", "angle"], units=["m", "m", "rad"], speed_rpm=rpm,
            state=TransientState.steady,
        )
        yield encode_window(header, np.vstack([c["x"], c["y"], c["angle"]]))


@pytest.fixture
def store(tmp_path):
    engine = make_engine(f"sqlite:///{tmp_path / 'pw.db'}")
    init_db(engine)
    yield session_factory(engine)
    engine.dispose()


def test_windows_flow_to_store_with_the_simulated_natural_frequency(bus, store):
    hub, edge = bus
    worker = Worker(hub, BatchedSink(store), ident=IdentConfig(order=2, harmonics=2, forgetting=0.998)).start()
    acks: list[int] = []
    ack_sub = edge.declare_subscriber(keys.ack_key("t", "m1", "p1"), lambda s: acks.extend(
        __import__("json").loads(s.payload.to_bytes())["seqs"]))
    try:
        pub = edge.declare_publisher(keys.window_key("t", "m1", "p1"), congestion_control=zenoh.CongestionControl.BLOCK)
        # the peers are connected and the worker's subscription has propagated (both ways: acks too)
        assert _wait(lambda: pub.matching_status.matching, 60), "the worker's window subscription never arrived"
        wait_matched(hub, keys.ack_key("t", "m1", "p1"))
        count = 40
        for frame in _windows(44.0, rpm=1500.0, count=count):
            pub.put(frame)
        assert _wait(lambda: worker.stats.stored + worker.stats.duplicates >= count), worker.stats
        assert worker.wait_idle()
        with store() as s:
            seqs = s.scalars(select(models.Window.seq).order_by(models.Window.seq)).all()
            f = np.array(s.scalars(select(models.Pole.f_hz).where(models.Pole.mode >= 0)).all())
        assert seqs == list(range(count)), "every published seq stored exactly once"
        assert _wait(lambda: sorted(set(acks)) == list(range(count))), "every seq acknowledged"
        # skip the first windows while the RLS state fills, then the dominant pole is the mode
        assert f.size > 0
        assert abs(np.median(f) - 44.0) / 44.0 < 0.05, np.median(f)
    finally:
        ack_sub.undeclare()
        worker.stop()


def test_malformed_window_is_counted_and_the_worker_keeps_running(bus, store):
    hub, edge = bus
    worker = Worker(hub, BatchedSink(store), ident=IdentConfig(order=2)).start()
    try:
        pub = edge.declare_publisher(keys.window_key("t", "m1", "p1"), congestion_control=zenoh.CongestionControl.BLOCK)
        assert _wait(lambda: pub.matching_status.matching, 60), "the worker's window subscription never arrived"
        pub.put(b"not a window")
        pub.put(b"PWW1\xff\xff\xff\xff")
        good = list(_windows(44.0, rpm=1500.0, count=3))
        pub.put(good[0][:-8])  # truncated sample block
        for frame in good:
            pub.put(frame)
        assert _wait(lambda: worker.stats.stored == 3), worker.stats
        assert worker.stats.malformed + worker.admission.stats.malformed == 3  # refused before the queue (#18)
        with store() as s:
            assert s.scalar(select(func.count()).select_from(models.Window)) == 3
    finally:
        worker.stop()


@pytest.mark.parametrize("fast", [True, False], ids=["batched", "reference"])
def test_resent_windows_are_acknowledged_once_stored_and_never_stored_twice(store, fast):
    class _Bus:  # the worker only declares publishers here; collect what it acknowledges
        def __init__(self):
            self.acks = []

        def declare_publisher(self, key):
            bus = self

            class _P:
                def put(self, payload):
                    if key.endswith("/ack"):
                        bus.acks.extend(__import__("json").loads(payload)["seqs"])

            return _P()

    bus = _Bus()
    worker = Worker(bus, ident=IdentConfig(order=2), **worker_path("fast" if fast else "legacy", store))
    frames = list(_windows(44.0, rpm=1500.0, count=5))
    assert worker.process_batch(frames) == [True] * 5
    assert worker.process_batch(frames[:2]) == [False, False]  # resent while this worker remembers them
    # a restarted worker: the store decides
    fresh = Worker(bus, ident=IdentConfig(order=2), **worker_path("fast" if fast else "legacy", store))
    assert fresh.process_batch(frames[2:4]) == [False, False]
    assert worker.process(b"junk") is None
    with store() as s:
        assert s.scalars(select(models.Window.seq).order_by(models.Window.seq)).all() == [0, 1, 2, 3, 4]
    assert sorted(bus.acks) == [0, 0, 1, 1, 2, 2, 3, 3, 4]
