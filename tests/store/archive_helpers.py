"""Real-looking windows for the archive tests: a simulated FE-rotor run through the edge pipeline
(:class:`edge.pipeline.Frontend`: keyphasor angle, transient capture, run ids), as an edge sends it."""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from schemas.wire import WindowHeader

T_START = 1_800_000_000_000_000_000  # 2027-01-15T08:00:00Z [ns]


@lru_cache(maxsize=4)
def _drafts(profile: str, seconds: float, fs: float, size: int, seed: int):
    from edge.pipeline import Frontend
    from edge.sources.base import Chunk
    from service.physics import simulate_run

    rec = simulate_run(profile=profile, duration=seconds, fs=fs, seed=seed, noise=0.02, rpm_max=3000.0)
    fe = Frontend(fs, machine="m1", start_ns=T_START, size=size)
    out = []
    for i in range(0, rec.x.size, size):
        sl = slice(i, i + size)
        out += fe.feed(Chunk(np.asarray(rec.x[sl], float), np.asarray(rec.y[sl], float), np.asarray(rec.key[sl], float)))
    return tuple(out + fe.flush())


def edge_windows(profile: str = "startup", seconds: float = 12.0, fs: float = 512.0, size: int = 512, seed: int = 1,
                 site: str = "s1", machine: str = "m1", point: str = "p1") -> list[tuple[WindowHeader, np.ndarray]]:
    """(header, float32 samples) of every window the edge would publish for a simulated run."""
    out = []
    for seq, d in enumerate(_drafts(profile, seconds, fs, size, seed)):
        h = WindowHeader(**d.header_fields(site, machine, point, seq))
        out.append((h, d.samples.astype("<f4")))
    return out
