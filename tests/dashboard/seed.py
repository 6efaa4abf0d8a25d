"""A small fleet written through the store's own functions, with poles whose covariances are known.

Each pole is built from a chosen (f, zeta) and a chosen Cov(f, zeta); its z-plane position and
Cov(Re z, Im z) follow from the identification engineer's maps (``fzeta_to_z``, ``fzeta_jacobian``),
so the two planes are consistent the way real poles are.
"""
from __future__ import annotations

import numpy as np

from schemas.poles import Pole, PoleFrame
from schemas.wire import TransientState, WindowHeader
from service.ident.poles import fzeta_jacobian, fzeta_to_z
from service.store.repository import save_window

FS = 512.0
N = 512
T0_NS = 1_800_000_000 * 10**9
SITE = "site-a"


def make_pole(f_hz: float, zeta: float, cov_fz: np.ndarray, mode: int = 1) -> Pole:
    z = complex(fzeta_to_z(np.array(f_hz), np.array(zeta), FS))
    g = fzeta_jacobian(np.array(z), FS)  # d(f, zeta) / d(Re z, Im z)
    gi = np.linalg.inv(g)
    cov_z = gi @ cov_fz @ gi.T
    return Pole(mode=mode, f_hz=f_hz, zeta=zeta, re=z.real, im=z.imag, f_sd=float(np.sqrt(cov_fz[0, 0])),
                zeta_sd=float(np.sqrt(cov_fz[1, 1])), harmonic=0, cov_z=cov_z.tolist(), cov_fz=cov_fz.tolist())


def cov_fz_for(i: int) -> np.ndarray:
    """A different, correlated covariance per window (ellipses of different size and tilt)."""
    sf = 0.15 + 0.05 * i  # [Hz]
    sz = 0.004 + 0.001 * i  # [-]
    rho = -0.6 + 0.2 * (i % 7)
    return np.array([[sf * sf, rho * sf * sz], [rho * sf * sz, sz * sz]])


def save(session, machine: str, seq: int, run: str, state: TransientState, speed: float, poles: dict[str, list[Pole]],
         point: str = "brg-right") -> None:
    t0 = T0_NS + seq * int(N / FS * 1e9)
    header = WindowHeader(site=SITE, machine=machine, point=point, seq=seq, t0_ns=t0, fs=FS, n=N,
                          channels=["x", "y"], units=["m", "m"], speed_rpm=speed, state=state, run_id=run)
    frames = [PoleFrame(site=SITE, machine=machine, point=point, channel=ch, seq=seq, t0_ns=t0,
                        t1_ns=t0 + int(N / FS * 1e9), speed_rpm=speed, state=state, order=2, poles=ps)
              for ch, ps in poles.items()]
    assert save_window(session, header, frames)


def seed_fleet(session) -> dict:
    """Two machines; pump-1 has a reference startup (run r1) and a later startup (r2). Returns the
    poles written, keyed by machine and run, as plain dicts."""
    written: dict = {"pump-1": {"r1": [], "r2": []}, "fan-2": {"r1": []}}
    seq = 0
    for run, f0 in (("r1", 44.0), ("r2", 41.0)):
        for i in range(6):
            speed = 1000.0 + 800.0 * i
            px = make_pole(f0 + 0.1 * i, 0.050 + 0.002 * i, cov_fz_for(i))
            py = make_pole(f0 - 1.3 + 0.1 * i, 0.045 + 0.002 * i, cov_fz_for(i + 1))
            save(session, "pump-1", seq, f"pump-1-{run}", TransientState.startup, speed, {"x": [px], "y": [py]})
            written["pump-1"][run] += [("x", px), ("y", py)]
            seq += 1
    for i in range(4):
        p = make_pole(38.0 + 0.2 * i, 0.06, cov_fz_for(i))
        save(session, "fan-2", i, "fan-2-r1", TransientState.coastdown, 5000.0 - 900 * i, {"x": [p], "y": [p]})
        written["fan-2"]["r1"] += [("x", p), ("y", p)]
    session.commit()
    written["next_seq"] = seq
    written["class"], written["region"] = seed_regions(session)
    return written


CLASS_COV = [[0.09, 0.0012], [0.0012, 4e-5]]
REGION = {"shape": "ellipse", "center": [31.0, 0.02], "axes": [1.5, 0.01], "angle_rad": 0.004}


def seed_regions(session):
    """A healthy reference class for pump-1 (store) and a fault region rule ('enter', far from the
    seeded poles so it never fires), both through the alarm engine's own functions."""
    from schemas.alarms import AlarmRuleIn
    from schemas.classes import ReferenceClass
    from service.alarms import create_rule, save_classes
    from service.store.repository import find_machine

    mid = find_machine(session, SITE, "pump-1")
    rc = ReferenceClass(name="healthy", features=["f_hz", "zeta"], mean=[44.2, 0.055], cov=CLASS_COV, n=12, source="test")
    save_classes(session, [rc], machine_id=mid)
    create_rule(session, AlarmRuleIn(name="rub region", machine_id=mid,
                                     spec={"kind": "region", "plane": "fz", "sense": "enter", "region": REGION}))
    session.commit()
    return rc, REGION
