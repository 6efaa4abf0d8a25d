"""Store fixtures and synthetic pole frames shared by the store, alarm and worker tests.

``db_url`` is parametrised over SQLite (a file in ``tmp_path``) and PostgreSQL (a fresh schema per
test, see :mod:`tests.pgfixture`), so every test that uses ``engine`` or ``Session`` runs on both.
Import the fixtures into an area's conftest: ``from tests.helpers.store import Session, db_url, engine``.
"""
from __future__ import annotations

import math
from collections.abc import Iterator

import pytest
from sqlalchemy import Engine

from schemas.poles import Pole, PoleFrame
from schemas.wire import Quality, TransientState, WindowHeader
from service.store.db import init_db, make_engine, session_factory
from service.store.partitions import forget_partitions

T0 = 1_800_000_000_000_000_000  # 2027-01-15T08:00:00Z [ns]
DT = 1_000_000_000  # 1 s [ns]


@pytest.fixture(params=["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)])
def db_url(request: pytest.FixtureRequest, tmp_path) -> Iterator[str]:
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'store.db'}"
    else:
        yield request.getfixturevalue("fresh_pg_schema")


@pytest.fixture
def engine(db_url: str) -> Iterator[Engine]:
    forget_partitions()
    eng = make_engine(db_url)
    init_db(eng)
    yield eng
    eng.dispose()


@pytest.fixture
def Session(engine: Engine):
    return session_factory(engine)


def pole(mode: int, f_hz: float, zeta: float, fs: float = 1000.0, f_sd: float = 0.1, zeta_sd: float = 0.005) -> Pole:
    """A pole with consistent z-plane coordinates: z = exp(s/fs), s = -zeta w + j w sqrt(1 - zeta^2)."""
    w = 2 * math.pi * f_hz
    mag = math.exp(-zeta * w / fs)
    arg = w * math.sqrt(1 - zeta * zeta) / fs
    return Pole(mode=mode, f_hz=f_hz, zeta=zeta, re=mag * math.cos(arg), im=mag * math.sin(arg), f_sd=f_sd,
                zeta_sd=zeta_sd, cov_z=[[1e-6, 2e-7], [2e-7, 3e-6]], cov_fz=[[f_sd**2, 1e-5], [1e-5, zeta_sd**2]])


def window(seq: int, *, site: str = "s1", machine: str = "m1", point: str = "p1", t0_ns: int | None = None,
           speed_rpm: float = 3000.0, state: TransientState = TransientState.steady, quality=(),
           poles: dict[str, list[Pole]] | None = None, run_id: str | None = None) -> tuple[WindowHeader, list[PoleFrame]]:
    t0 = T0 + seq * DT if t0_ns is None else t0_ns
    q = [Quality(x) for x in quality]
    h = WindowHeader(site=site, machine=machine, point=point, seq=seq, t0_ns=t0, fs=1000.0, n=1000,
                     channels=["x", "y"], units=["m", "m"], speed_rpm=speed_rpm, state=state, quality=q, run_id=run_id)
    if poles is None:
        poles = {"x": [pole(1, 44.0, 0.05), pole(2, 120.0, 0.03)]}
    frames = [PoleFrame(site=site, machine=machine, point=point, channel=ch, seq=seq, t0_ns=t0, t1_ns=t0 + DT,
                        speed_rpm=speed_rpm, state=state, quality=q, order=2 * len(ps), poles=ps)
              for ch, ps in poles.items()]
    return h, frames
