"""Read a measured 1X Bode table: one row per revolution (or per speed), speed, amplitude, phase.

Columns (CSV with a header; the unit is in the column name):
  speed      ``rpm``
  amplitude  ``amp_1x_um`` [um] | ``amp_1x_m`` [m] | ``amp_1x`` or ``amp_1x_mil`` [mil = 25.4 um]
             (peak); ``amplitude_um`` / ``amplitude_m`` / ``amplitude_mil`` accepted too
  phase      ``phase_1x_deg`` | ``phase_deg`` [deg]
The complex 1X is H = amplitude exp(j phase): the phase falls through a resonance (the file's
convention; the RK-4 run-up's phase goes -80 -> -180 -> -260 deg through the critical).
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

__all__ = ["read_bode"]

_AMP = {"amp_1x_um": 1e-6, "amplitude_um": 1e-6, "amp_1x_m": 1.0, "amplitude_m": 1.0,
        "amp_1x_mil": 25.4e-6, "amplitude_mil": 25.4e-6, "amp_1x": 25.4e-6}
_PHASE = ("phase_1x_deg", "phase_deg")


def read_bode(path) -> tuple[np.ndarray, np.ndarray, dict]:
    """(rpm [rpm], H [m] complex, info) from a Bode CSV (see module docstring)."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{p}: no such file")
    with p.open(newline="") as fh:
        reader = csv.DictReader(fh)
        cols = reader.fieldnames or []
        rows = list(reader)
    if "rpm" not in cols:
        raise ValueError(f"{p}: no 'rpm' column (columns: {', '.join(cols)})")
    amp_col = next((c for c in _AMP if c in cols), None)
    ph_col = next((c for c in _PHASE if c in cols), None)
    if amp_col is None or ph_col is None:
        raise ValueError(f"{p}: need an amplitude column ({', '.join(_AMP)}) and a phase column "
                         f"({', '.join(_PHASE)}); got {', '.join(cols)}")
    try:
        rpm = np.array([float(r["rpm"]) for r in rows])
        amp = np.array([float(r[amp_col]) for r in rows]) * _AMP[amp_col]
        ph = np.radians([float(r[ph_col]) for r in rows])
    except (TypeError, ValueError) as e:
        raise ValueError(f"{p}: non-numeric value ({e})") from None
    ok = np.isfinite(rpm) & np.isfinite(amp) & np.isfinite(ph) & (rpm > 0)
    if ok.sum() < 20:
        raise ValueError(f"{p}: only {int(ok.sum())} usable rows (need >= 20)")
    return rpm[ok], amp[ok] * np.exp(1j * ph[ok]), {"file": str(p), "amplitude_column": amp_col,
                                                    "phase_column": ph_col, "rows": int(ok.sum()),
                                                    "dropped_rows": int((~ok).sum())}
