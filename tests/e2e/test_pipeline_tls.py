"""The pipeline over a secured bus: TLS + mTLS + user/password + router ACL (files from `polewatch certs`).

Simulated rotor -> edge client session -> TLS router -> worker client session -> store, acks back to
the edge; a window the edge publishes under another machine's key is dropped by the router.
"""
from __future__ import annotations

import json

import numpy as np
import pytest
import zenoh
from sqlalchemy import select

from polewatch.commands.certs import parse_edge, parse_worker, write_bus_files
from schemas import keys
from schemas.bus import free_tcp_port, open_session
from schemas.wire import TransientState, WindowHeader, encode_window
from service.ident import IdentConfig
from service.physics.jeffcott import Jeffcott, JeffcottStream
from service.store import models
from service.store.db import init_db, make_engine, session_factory
from service.worker import BatchedSink, Worker
from tests.helpers.wait import wait_until as _wait

FS, N = 512.0, 512


def _windows(site: str, machine: str, count: int, f_n: float = 44.0, rpm: float = 1500.0):
    stream = JeffcottStream(Jeffcott(f_n=f_n), FS, speed=lambda t: np.full_like(t, rpm * 2 * np.pi / 60), seed=3)
    for seq in range(count):
        c = stream.next(N)
        header = WindowHeader(site=site, machine=machine, point="p1", seq=seq,
                              t0_ns=1_700_000_000_000_000_000 + int(c["t"][0] * 1e9), fs=FS, n=N,
                              channels=["x", "y", "angle"], units=["m", "m", "rad"], speed_rpm=rpm,
                              state=TransientState.steady)
        yield encode_window(header, np.vstack([c["x"], c["y"], c["angle"]]))


@pytest.fixture
def secured(tmp_path):
    pki = tmp_path / "pki"
    write_bus_files(pki, [parse_edge("t/m1"), parse_edge("t/m2"), parse_worker("w=pw/t/**")], ["localhost"])
    port = free_tcp_port()
    router = open_session("router", listen=[f"tls/127.0.0.1:{port}"], config_file=pki / "zenoh" / "router.json5")
    ep = f"tls/localhost:{port}"
    sessions = {name: open_session("client", connect=[ep], config_file=pki / "zenoh" / f"{name}.json5")
                for name in ("worker-w", "edge-t-m1")}
    engine = make_engine(f"sqlite:///{tmp_path / 'pw.db'}")
    init_db(engine)
    yield sessions, session_factory(engine)
    for zs in sessions.values():
        zs.close()
    router.close()
    engine.dispose()


def test_windows_flow_over_tls_and_acl_and_a_forged_machine_is_dropped(secured):
    sessions, store = secured
    worker = Worker(sessions["worker-w"], BatchedSink(store), keys_expr="pw/t/**",
                    ident=IdentConfig(order=2, harmonics=2, forgetting=0.998)).start()
    edge = sessions["edge-t-m1"]
    acks: list[int] = []
    edge.declare_subscriber(keys.ack_key("t", "m1", "p1"),
                            lambda s: acks.extend(json.loads(s.payload.to_bytes())["seqs"]))
    try:
        own = edge.declare_publisher(keys.window_key("t", "m1", "p1"), congestion_control=zenoh.CongestionControl.BLOCK)
        forged = edge.declare_publisher(keys.window_key("t", "m2", "p1"), congestion_control=zenoh.CongestionControl.BLOCK)
        frames = list(_windows("t", "m1", 30))
        # the worker's subscription reaches the edge through the router: resend the first until acked
        assert _wait(lambda: (own.put(frames[0]), 0 in acks)[1]), "no ack over TLS"
        for frame in _windows("t", "m2", 5):
            forged.put(frame)
        for frame in frames[1:]:
            own.put(frame)
        assert _wait(lambda: set(range(30)) <= set(acks)), sorted(set(acks))
        assert worker.wait_idle()
        with store() as s:
            machines = s.scalars(select(models.Machine.name)).all()
            seqs = sorted(set(s.scalars(select(models.Window.seq)).all()))
            f = np.array(s.scalars(select(models.Pole.f_hz).where(models.Pole.mode >= 0)).all())
        assert machines == ["m1"], "the window under m2's key never reached the worker"
        assert seqs == list(range(30))
        assert abs(np.median(f) - 44.0) / 44.0 < 0.05, np.median(f)
    finally:
        worker.stop()
