"""The stored report body: the JSON of ``polewatch diagnose --measured``, plus ``curves`` and ``job``.

``jsonable`` converts a :class:`service.diagnosis.diagnose.Diagnosis` dict as the CLI's JSON
writer does (complex -> {"re", "im"}, numpy scalars and arrays -> Python), and NaN/inf -> null:
the database's JSON (PostgreSQL jsonb) has no NaN, and neither has JSON itself.

``curves`` are the per-speed-band series the dashboard draws, measured against the calibrated
model and the named cause's extended model (null when no cause was named):
``{"speed_rpm": [...], "measured": {...}, "model": {...}, "candidate": {...} | null}`` with keys
``amp_1x_m`` (1X amplitude [m]), ``phase_1x_deg`` (1X phase lag of the peak after the keyphasor
[deg], 0..360), ``f1_hz`` / ``zeta1`` (the dominant free-vibration pole), direction x, and the
same with ``_y`` for direction y (``amp_1x_y_m``, ...).
"""
from __future__ import annotations

import math

import numpy as np


def jsonable(v):
    """A JSON-safe copy of ``v`` (see module docstring)."""
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    if isinstance(v, complex):
        return {"re": jsonable(v.real), "im": jsonable(v.imag)}
    if isinstance(v, np.generic):
        return jsonable(v.item())
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if v is None or isinstance(v, (bool, int, str)):
        return v
    raise TypeError(f"not JSON serialisable: {type(v).__name__}")


def _series(a) -> list:
    return [float(x) if np.isfinite(x) else None for x in np.asarray(a, float)]


def feature_curves(feat) -> dict | None:
    """The curve keys of one :class:`service.diagnosis.features.Features` (None for None)."""
    if feat is None:
        return None
    out = {}
    for i, suffix in ((0, ""), (1, "_y")):
        H1 = feat.H[i, 0]
        out[f"amp_1x{suffix}_m"] = _series(np.abs(H1))
        out[f"phase_1x{suffix}_deg"] = _series(np.mod(-np.degrees(np.angle(H1)), 360.0))
        out[f"f1{suffix}_hz"] = _series(feat.f[i])
        out[f"zeta1{suffix}"] = _series(feat.zeta[i])
    return out


def curves(diag) -> dict | None:
    """``body["curves"]`` of a Diagnosis kept with its features; None without them."""
    if diag.meas is None:
        return None
    return {"speed_rpm": _series(diag.meas.omega * 60 / (2 * np.pi)),
            "measured": feature_curves(diag.meas), "model": feature_curves(diag.calibrated),
            "candidate": feature_curves(diag.extended)}


def report_body(diag, job: dict) -> dict:
    """The full stored body: the diagnose JSON, ``curves`` and ``job``."""
    body = jsonable(diag.to_dict())
    body["curves"] = curves(diag)
    body["job"] = jsonable(job)
    return body
