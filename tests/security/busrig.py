"""Shared pieces of the bus-admission tests (issue #18): a loopback Zenoh hub with an in-process
worker on a SQLite store, edges built from the real Publisher + Buffer, and an attacker session."""
from __future__ import annotations

import json
import struct

import numpy as np
import zenoh
from sqlalchemy import func, select

from edge.buffer import Buffer
from edge.publisher import Publisher
from schemas.bus import free_tcp_port, open_session
from schemas.wire import MAGIC, TransientState, WindowHeader, encode_window
from service.ident import IdentConfig
from service.ingest.admission import Admission, AdmissionConfig
from service.ingest.known import known_loader
from service.store import models
from service.store.db import init_db, make_engine, session_factory
from service.worker import BatchedSink, Worker
from tests.helpers.wait import wait_until

FS, N = 512.0, 128
T0 = 1_700_000_000_000_000_000


def samples(n: int = N, seed: int = 0, channels: int = 2) -> np.ndarray:
    """Noise through a lightly damped resonance (an AR(2) at ~40 Hz): something to identify [m]."""
    rng = np.random.default_rng(seed)
    r, th = 0.98, 2 * np.pi * 40.0 / FS
    out = np.zeros((channels, n))
    e = 1e-6 * rng.standard_normal((channels, n))
    for k in range(2, n):
        out[:, k] = 2 * r * np.cos(th) * out[:, k - 1] - r * r * out[:, k - 2] + e[:, k]
    return out


def fields(seq: int, n: int = N) -> dict:
    """WindowHeader fields but site/machine/point/seq (what Publisher.publish takes)."""
    return dict(t0_ns=T0 + int(seq * n / FS * 1e9), fs=FS, n=n, channels=["x", "y"], units=["m", "m"],
                speed_rpm=1500.0, state=TransientState.steady)


def frame(site: str, machine: str, point: str, seq: int, n: int = N, epoch: int = 0, data=None) -> bytes:
    h = WindowHeader(site=site, machine=machine, point=point, seq=seq, epoch=epoch, **fields(seq, n))
    return encode_window(h, samples(n, seed=seq) if data is None else data)


def raw_frame(header: dict, body: bytes) -> bytes:
    """A frame with a hand-written header (json.dumps writes Infinity, as an attacker can)."""
    head = json.dumps(header).encode()
    return MAGIC + struct.pack("<I", len(head)) + head + body


class Rig:
    """hub (worker side, listening), and new sessions connected to it for edges and attackers."""

    def __init__(self, tmp_path, register: str = "auto", **admission):
        self.endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
        self.hub = open_session("peer", listen=[self.endpoint])
        self.engine = make_engine(f"sqlite:///{tmp_path / 'pw.db'}")
        init_db(self.engine)
        self.sf = session_factory(self.engine)
        self.sessions: list[zenoh.Session] = []
        self.publishers: list[Publisher] = []
        self.admission_kw = dict(register=register, **admission)
        self.worker: Worker | None = None

    def start_worker(self) -> Worker:
        adm = Admission(AdmissionConfig(**self.admission_kw), known_loader(self.sf))
        self.worker = Worker(self.hub, BatchedSink(self.sf), ident=IdentConfig(order=2, harmonics=0), admission=adm).start()
        return self.worker

    def session(self) -> zenoh.Session:
        s = open_session("client", connect=[self.endpoint])  # a peer hub routes for clients, not between peers
        self.sessions.append(s)
        return s

    def edge(self, site: str, machine: str, buffer: Buffer | None = None, session=None) -> Publisher:
        p = Publisher(session or self.session(), site, machine, buffer or Buffer(), ack_timeout=0.5, probe_every=0.2)
        self.publishers.append(p)
        return p

    def raw_publisher(self, session, key: str, matched: bool = False):
        """A publisher on ``key``; ``matched``: return once Zenoh reports a subscriber for it (the
        condition a fixed "let the subscription propagate" sleep only hoped for)."""
        pub = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        if matched:
            assert wait_until(lambda: pub.matching_status.matching, 60), f"no subscriber for {key}"
        return pub

    def count(self, model, *where) -> int:
        with self.sf() as s:
            return int(s.scalar(select(func.count()).select_from(model).where(*where)))

    def windows_of(self, machine: str) -> int:
        return self.count(models.Window, models.Window.point_id.in_(
            select(models.Point.id).join(models.Machine).where(models.Machine.name == machine)))

    def close(self) -> None:
        for p in self.publishers:
            p.close()
        if self.worker is not None:
            self.worker.stop()
        for s in self.sessions:
            s.close()
        self.hub.close()
        self.engine.dispose()


def drain(pub: Publisher, timeout: float = 30.0) -> bool:
    """Tick the publisher (replays, ack flushes) until its buffer is empty."""
    def done():
        pub.tick()
        return pub.buffer.frames == 0
    return wait_until(done, timeout, step=0.1)
