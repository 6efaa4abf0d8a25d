"""Shared helpers: a synthetic startup recording and a stand-in worker that stores and acks."""
from __future__ import annotations

import threading

import numpy as np
import pytest

from schemas import keys
from schemas.bus import free_tcp_port, open_session
from schemas.epoch import frame_digest
from schemas.wire import AckFrame, decode_window
from tests.helpers.wait import wait_until


def startup_arrays(seconds=20.0, fs=1024.0, rpm1=3000.0, rest=1.0, seed=0):
    """Rest, then a linear startup to ``rpm1``; x, y a 1X unbalance response [m]; 0/1 keyphasor."""
    t = np.arange(int(seconds * fs)) / fs
    rpm = np.clip((t - rest) / (seconds - rest), 0, 1) * rpm1
    phi = np.concatenate(([0.0], np.cumsum(rpm[:-1] * 2 * np.pi / 60) / fs))
    turns = np.floor(phi / (2 * np.pi))
    key = np.concatenate(([0.0], (np.diff(turns) > 0).astype(float)))
    rng = np.random.default_rng(seed)
    x = 1e-3 + 20e-6 * np.cos(phi) + 1e-7 * rng.standard_normal(len(t))
    y = 1e-3 + 20e-6 * np.sin(phi) + 1e-7 * rng.standard_normal(len(t))
    return {"t": t, "x": x, "y": y, "key": key}


def wait_matched(session, key: str, timeout: float = 60.0) -> None:
    """Block until ``session`` sees a subscriber matching the concrete ``key`` (Zenoh matching
    status): the condition a fixed "let the subscription propagate" sleep only hoped for."""
    pub = session.declare_publisher(key)
    try:
        assert wait_until(lambda: pub.matching_status.matching, timeout), f"no subscriber on {key} within {timeout} s"
    finally:
        pub.undeclare()


def wait_acker_linked(agent_session, acker_session, site="s1", machine="m1", point="p1") -> None:
    """The agent's windows reach the acker's subscriber and the acker's acks reach the agent's."""
    wait_matched(agent_session, keys.window_key(site, machine, point))
    wait_matched(acker_session, keys.ack_key(site, machine, point))


class Acker:
    """Subscribes to windows, keeps them by (point, seq), acks each; ``enabled=False`` is an outage."""

    def __init__(self, session):
        self.session = session
        self.enabled = True
        self.stored: dict[tuple[str, int], object] = {}
        self.received = 0
        self.duplicates = 0
        self._lock = threading.Lock()
        self._pubs = {}
        self._sub = session.declare_subscriber(keys.ALL_WINDOWS, self._on)

    def _on(self, sample):
        if not self.enabled:
            return
        frame = sample.payload.to_bytes()
        header, samples = decode_window(frame)
        with self._lock:
            self.received += 1
            k = (header.point, header.seq)
            if k in self.stored:
                self.duplicates += 1
            else:
                self.stored[k] = (header, np.array(samples))
            key = keys.ack_key(header.site, header.machine, header.point)
            pub = self._pubs.get(key) or self._pubs.setdefault(key, self.session.declare_publisher(key))
        pub.put(AckFrame(point=header.point, seqs=[header.seq], epoch=header.epoch,  # the edge checks all three (#18)
                         digests=[frame_digest(frame)]).model_dump_json())

    def close(self):
        self._sub.undeclare()
        for p in self._pubs.values():
            p.undeclare()


@pytest.fixture
def zenoh_pair():
    """Two peer sessions on loopback: (agent side, service side)."""
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    a = open_session("peer", listen=[ep])
    b = None
    try:
        b = open_session("peer", connect=[ep])
        yield a, b
    finally:
        if b is not None:
            b.close()
        a.close()
