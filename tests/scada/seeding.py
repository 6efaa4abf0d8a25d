"""Store one window with one pole and run the alarm engine on it, as the worker would."""
from __future__ import annotations

from datetime import UTC, datetime

from schemas.poles import Pole, PoleFrame
from schemas.wire import TransientState, WindowHeader
from service.alarms import evaluate
from service.store.repository import save_window

T0 = 1_800_000_000_000_000_000


def store_window(sf, site: str, machine: str, seq: int, zeta: float, f_hz: float = 44.0) -> None:
    header = WindowHeader(site=site, machine=machine, point="p1", seq=seq, t0_ns=T0 + seq * 10**9, fs=512.0, n=512,
                          channels=["x"], units=["m"], speed_rpm=3000.0, state=TransientState.steady)
    pole = Pole(mode=0, f_hz=f_hz, zeta=zeta, re=0.8, im=0.5, f_sd=0.1, zeta_sd=0.001, harmonic=0,
                cov_z=[[1e-6, 0], [0, 1e-6]], cov_fz=[[0.01, 0], [0, 1e-6]])
    frame = PoleFrame(site=site, machine=machine, point="p1", channel="x", seq=seq, t0_ns=header.t0_ns,
                      t1_ns=header.t0_ns + 10**9, speed_rpm=3000.0, order=2, poles=[pole])
    with sf() as s:
        assert save_window(s, header, [frame])
        evaluate(s, [frame], now=datetime.now(UTC))
        s.commit()
