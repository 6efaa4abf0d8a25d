"""Simulated machines for the diagnosis-service tests: the demo's FE rotor (rig seed-a) with a
hidden fault, run up 0 -> 7000 rpm, through the edge pipeline (keyphasor angle, transient
capture, run ids), stored as the worker stores it (windows + archived samples)."""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from schemas.wire import WindowHeader

T_START = 1_800_000_000_000_000_000  # 2027-01-15T08:00:00Z [ns]
RAMP_S = 60.0  # [s] shorter than the demo's 140 s run-up, to stay quick (as tests/diagnosis do)


def faults_of(kind: str) -> tuple:
    from service.physics.faults import Preload, SupportAnisotropy

    return {"healthy": (), "anisotropy": (SupportAnisotropy(ratio=1.2),),
            "preload": (Preload(force=40.0, direction=math.pi / 2),)}[kind]


@lru_cache(maxsize=6)
def _drafts(kind: str, ramp_s: float, seed: int, fs: float = 512.0, size: int = 512, probe_angles_deg=(0.0, 90.0)):
    from edge.pipeline import Frontend
    from edge.sources.base import Chunk
    from service.physics import SpeedProfile, simulate_run

    # the run-up, then 8 s at the top: the steady windows after it close the run
    prof = SpeedProfile((0.0, ramp_s), (0.0, 7000.0))
    rec = simulate_run(profile=prof, duration=ramp_s + 8.0, fs=fs, seed=seed, faults=faults_of(kind))
    # what two probes along probe_angles_deg (from the horizontal x towards the vertical y) read
    a1, a2 = np.radians(probe_angles_deg)
    p1 = rec.x * np.cos(a1) + rec.y * np.sin(a1)
    p2 = rec.x * np.cos(a2) + rec.y * np.sin(a2)
    fe = Frontend(fs, machine="m", start_ns=T_START, size=size)
    out = []
    for i in range(0, rec.x.size, size):
        sl = slice(i, i + size)
        out += fe.feed(Chunk(np.asarray(p1[sl], float), np.asarray(p2[sl], float), np.asarray(rec.key[sl], float)))
    return tuple(out + fe.flush())


def store_run(Session, kind: str = "healthy", *, machine: str = "m1", site: str = "s1", point: str = "p1",
              ramp_s: float = RAMP_S, seed: int = 1, t_offset_ns: int = 0, seq0: int = 0,
              probe_angles_deg=(0.0, 90.0)) -> int:
    """Store a simulated run-up as the worker would (windows, no poles, archived samples); the run id.
    ``probe_angles_deg``: the archived channels are probes along these directions, not x and y."""
    from sqlalchemy import select

    from service.store import models as m
    from service.store.archive import ArchiveItem, save_samples
    from service.store.writes import save_windows

    items, arch = [], []
    for i, d in enumerate(_drafts(kind, ramp_s, seed, probe_angles_deg=tuple(probe_angles_deg))):
        f = d.header_fields(site, machine, point, seq0 + i)
        f["t0_ns"] += t_offset_ns
        if f["run_id"]:
            f["run_id"] = f["run_id"].replace("m:", f"{machine}:") + (f"+{t_offset_ns}" if t_offset_ns else "")
        h = WindowHeader(**f)
        items.append((h, []))
        arch.append(ArchiveItem(h, d.samples.astype("<f4")))
    with Session() as s:
        save_windows(s, items)
        save_samples(s, arch)
        s.commit()
        mid = s.scalar(select(m.Machine.id).where(m.Machine.name == machine))
        return s.scalar(select(m.Run.id).where(m.Run.machine_id == mid, m.Run.state == "startup")
                        .order_by(m.Run.t_start_ns.desc()).limit(1))
