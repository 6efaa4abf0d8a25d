"""Simulated startups with a hidden cause for the diagnosis E2E test (issue #16): the hidden-effect
generator of tests/diagnosis (:mod:`service.diagnosis.hidden`: the seed-a rotor's reduced model with a
drawn cause, magnitude and nuisances), run up for its duration and then held exactly at its top speed a few
seconds so the edge's transient capture ends the run, cut into windows by the edge pipeline
(keyphasor angle, capture, run ids) exactly as an edge agent publishes them."""
from __future__ import annotations

from functools import lru_cache

import numpy as np

HOLD_S = 8.0  # [s] at top speed after the run-up: steady windows that close the run


def _record(seed: int, cause: str, duration: float) -> dict[str, np.ndarray]:
    from service.diagnosis.hidden import draw_case, speed_profile
    from service.diagnosis.reduced import simulate

    case = draw_case(seed, cause, duration=duration)
    # hidden.measure, continued at the top speed (speed_profile holds it past the duration)
    rng = np.random.default_rng(case.seed + 7919)
    t = np.arange(int(round((case.duration + HOLD_S) * case.fs))) / case.fs
    omega = speed_profile(t, case.rpm_max, case.duration, case.curvature, case.wobble)
    omega[t > case.duration] = omega[t <= case.duration][-1]  # held exactly: steady, no wobble
    phi0 = rng.uniform(0, 2 * np.pi)
    phi = phi0 + np.concatenate(([0.0], np.cumsum(0.5 * (omega[1:] + omega[:-1])) / case.fs))
    x, y = simulate(case.model, phi, omega, case.fs, seed=case.seed + 104729)
    turns = np.floor((phi - phi0) / (2 * np.pi))
    key = np.concatenate(([0.0], (np.diff(turns) > 0).astype(float)))
    key = np.maximum(key, np.concatenate(([0.0], key[:-1])))
    return {"t": t, "x": x, "y": y, "key": key, "fs": np.array(case.fs)}


@lru_cache(maxsize=4)
def drafts(seed: int, cause: str, duration: float = 60.0, machine: str = "m", start_ns: int = 0):
    """The edge's window drafts of that startup (tuple, cached: both databases publish the same)."""
    from edge.pipeline import Frontend
    from edge.sources.base import Chunk

    rec = _record(seed, cause, duration)
    fs = float(rec["fs"])
    fe = Frontend(fs, machine=machine, start_ns=start_ns, size=512)
    out = []
    for i in range(0, rec["x"].size, 512):
        sl = slice(i, i + 512)
        out += fe.feed(Chunk(rec["x"][sl], rec["y"][sl], rec["key"][sl]))
    return tuple(out + fe.flush())
