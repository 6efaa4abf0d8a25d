"""Fixtures: a real SQLite store in tmp_path filled through the store's own repository, tokens per role,
and a TestClient over ``create_app`` (lifespan run, Zenoh off unless a test opens a bus)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import UTC, datetime

import pytest
from fastapi.testclient import TestClient

from schemas.poles import Pole, PoleFrame
from schemas.wire import TransientState, WindowHeader
from service.alarms import evaluate
from service.api.app import create_app
from service.api.auth import create_token
from service.api.settings import Settings
from service.store.db import init_db, make_engine, session_factory
from service.store.repository import save_window

T0 = 1_800_000_000_000_000_000  # 2027-01-15T08:00:00Z [ns]
DT = 1_000_000_000  # one window per second [ns]
FS, N = 1000.0, 1000  # a 1 s window


def make_pole(mode: int, f_hz: float, zeta: float, fs: float = FS) -> Pole:
    # z = exp(s T) with s = -zeta w + j w sqrt(1 - zeta^2), w = 2 pi f
    w = 2 * math.pi * f_hz
    re_s, im_s = -zeta * w, w * math.sqrt(max(0.0, 1 - zeta * zeta))
    mag = math.exp(re_s / fs)
    return Pole(mode=mode, f_hz=f_hz, zeta=zeta, re=mag * math.cos(im_s / fs), im=mag * math.sin(im_s / fs),
                f_sd=0.01 * f_hz, zeta_sd=0.1 * zeta, cov_z=[[1e-8, 0.0], [0.0, 1e-8]],
                cov_fz=[[(0.01 * f_hz) ** 2, 0.0], [0.0, (0.1 * zeta) ** 2]])


def store_window(session, site: str, machine: str, point: str, seq: int, *, speed_rpm: float = 3000.0,
                 poles: dict[str, list[tuple[int, float, float]]] | None = None, quality=(), t0_ns: int | None = None,
                 state: TransientState = TransientState.steady, evaluate_alarms: bool = False):
    t0 = T0 + seq * DT if t0_ns is None else t0_ns
    header = WindowHeader(site=site, machine=machine, point=point, seq=seq, t0_ns=t0, fs=FS, n=N,
                          channels=["x", "y"], units=["m", "m"], speed_rpm=speed_rpm, state=state,
                          quality=list(quality))
    frames = [
        PoleFrame(site=site, machine=machine, point=point, channel=ch, seq=seq, t0_ns=t0, t1_ns=t0 + DT,
                  speed_rpm=speed_rpm, state=state, quality=list(quality), order=2 * len(ps),
                  poles=[make_pole(*p) for p in ps])
        for ch, ps in (poles or {}).items()
    ]
    new = save_window(session, header, frames)
    events = evaluate(session, frames, now=datetime.now(UTC)) if new and evaluate_alarms else []
    session.commit()
    return events if evaluate_alarms else new


def feed(sessions, seq: int, zeta: float, *, machine: str = "pump1", f_hz: float = 30.0) -> list:
    """One window of plant/<machine>/de with one x pole, through save_window and the alarm engine
    (what the worker does); returns the alarm events it caused."""
    with sessions() as s:
        return store_window(s, "plant", machine, "de", seq, poles={"x": [(1, f_hz, zeta)]}, evaluate_alarms=True)


DAMPING_RULE = {"name": "zeta floor", "spec": {"kind": "damping_floor", "mode": 1, "alert": 0.03, "danger": 0.01}}


@dataclass
class Api:
    client: TestClient
    tokens: dict[str, str]
    sessions: object  # sessionmaker over the same database
    url: str

    def h(self, role: str = "viewer") -> dict[str, str]:
        return {"Authorization": f"Bearer {self.tokens[role]}"}

    def get(self, path: str, role: str = "viewer", **kw):
        return self.client.get(path, headers={**self.h(role), **kw.pop("headers", {})}, **kw)

    def post(self, path: str, role: str = "viewer", **kw):
        return self.client.post(path, headers={**self.h(role), **kw.pop("headers", {})}, **kw)

    def call(self, method: str, path: str, role: str = "viewer", **kw):
        return self.client.request(method, path, headers={**self.h(role), **kw.pop("headers", {})}, **kw)


def _tokens(sessions) -> dict[str, str]:
    with sessions() as s:
        return {role: create_token(s, role, f"test-{role}") for role in ("viewer", "operator", "engineer", "admin")}


@pytest.fixture
def db_url(tmp_path) -> str:
    return f"sqlite:///{tmp_path / 'pw.db'}"


@pytest.fixture
def sessions(db_url):
    engine = make_engine(db_url)
    init_db(engine)
    yield session_factory(engine)
    engine.dispose()


@pytest.fixture
def api(db_url, sessions):
    tokens = _tokens(sessions)
    app = create_app(Settings(db_url=db_url, presence=False, stream_poll_s=0.2))
    with TestClient(app) as client:
        yield Api(client, tokens, sessions, db_url)
