"""Nominal model vs the seed's measured natural frequencies (``../shared/data/measured/seed_poles.csv``).

The shared data folder is found beside the repository root (``<root>/../shared``), or at the
environment variable POLEWATCH_SHARED.
"""
from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

from service.physics.beam import AX, AY, dof
from service.physics.faults import SupportAnisotropy
from service.physics.modal import campbell, eigen
from service.physics.model import build_model

ROOT = Path(__file__).resolve().parents[2]


def shared_dir() -> Path:
    return Path(os.environ.get("POLEWATCH_SHARED", ROOT.parent / "shared"))


def measured_seed_poles(path: Path | None = None) -> list[dict]:
    """Rows of seed_poles.csv (setup, condition, direction, f_hz, ...); f_hz as float."""
    p = path or shared_dir() / "data" / "measured" / "seed_poles.csv"
    if not p.is_file():
        raise FileNotFoundError(f"measured seed poles not found at {p} (set POLEWATCH_SHARED)")
    with p.open() as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        r["f_hz"] = float(r["f_hz"])
    return rows


def first_mode_hv(rig="seed-a", faults=(), rpm: float = 0.0) -> tuple[float, float]:
    """First natural frequency [Hz] of the horizontally and the vertically dominated mode."""
    c = campbell(rig, [rpm], n_modes=2, faults=faults)
    f, xs = c.freq_hz[0], c.x_share[0]
    if abs(f[0] - f[1]) < 1e-9:  # isotropic: the degenerate pair has no preferred direction
        return float(f[0]), float(f[0])
    return float(f[np.argmax(xs)]), float(f[np.argmin(xs)])


def _bisect(fun, lo, hi, target, n=30, log=True):
    for _ in range(n):
        mid = np.sqrt(lo * hi) if log else 0.5 * (lo + hi)
        if fun(mid) < target:
            lo = mid
        else:
            hi = mid
    return mid


def anisotropy_ratio_for_split(rig="seed-a", ratio_hv: float = 44.0 / 42.7) -> float:
    """support_anisotropy ratio (kxx/kyy) whose first-mode f_h/f_v equals ``ratio_hv``."""
    return float(_bisect(lambda r: np.divide(*first_mode_hv(rig, [SupportAnisotropy(ratio=r)])), 1.0, 10.0, ratio_hv))


def moment_stiffness_for(f_target: float, rig="seed-a") -> float:
    """Rotational stiffness [N m/rad] at both bearings that would put the first mode at ``f_target``."""
    base = build_model(rig)
    nodes = [s.node for s in base.rig.supports]

    def f1(kr):
        K = base.K.copy()
        for nd in nodes:
            for a in (AX, AY):
                K[dof(nd, a), dof(nd, a)] += kr
        s, _ = eigen(base.M, base.C, K, 1)
        return s.imag[0] / (2 * np.pi)

    return float(_bisect(f1, 1e-3, 1e6, f_target))


def seed_comparison(rig="seed-a") -> dict:
    """Measured (Setup A reference) vs nominal model first natural frequency, both directions."""
    rows = [r for r in measured_seed_poles() if r["setup"] == "A" and r["condition"] == "reference"]
    meas = {r["direction"]: r["f_hz"] for r in rows}
    fh, fv = first_mode_hv(rig)
    return {
        "measured_hz": meas,
        "model_hz": {"horizontal": fh, "vertical": fv},
        "rel_error": {"horizontal": fh / meas["horizontal"] - 1, "vertical": fv / meas["vertical"] - 1},
    }
