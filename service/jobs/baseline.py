"""Baseline calibration of a machine's model version, learned from its first healthy runs.

``polewatch diagnose`` calibrates the nominal model on every run by itself (stiffness, damping,
unbalance, runout, noise) within wide bounds (first mode x0.7-1.3, damping x0.1-20), so that an
ordinary mismatch between rig file and machine is not called a fault. On a machine watched for
months that width also absorbs a slow change. The baseline pins what the machine's healthy runs
agree on: the median stiffness and damping scales of the calibrations of its first N runs
diagnosed ``none`` against this model version (their reports hold them: the calibration step of
``diagnose_record``), kept on the version. Later runs are diagnosed with the calibration bounds
narrowed around it (:func:`bounds`): f0 within +-max(F0_TOL, 2 x the runs' spread), damping within
x/÷ Z_TOL. A uniform stiffness change then shows as a calibration at its bound and a residual the
candidates must explain, instead of being calibrated away.

Explicit baseline run ids (``PUT .../model`` with a list) are calibrated directly with the same
calibration step (:func:`calibrate_record`), when the diagnoser first needs the version.

The machine's healthy reference run (``reference_run_id``), when set, goes to ``diagnose_record``
as ``reference=``: the calibration is then made on it and frozen (as ``--reference``).
"""
from __future__ import annotations

from datetime import datetime

import numpy as np

from schemas.models import DEFAULT_PROBE_ANGLES

F0_TOL = 0.03   # relative half-width of the f0 bound around the baseline (3 %: ~6 % in stiffness)
Z_TOL = 1.6     # damping bound: baseline x/÷ this (the damping search steps by x1.6)


def aggregate(calibrations: list[dict], run_ids: list[int], *, now: datetime) -> dict:
    """The baseline values of a version from the calibration dicts of its healthy runs."""
    s = np.array([c["stiffness_scale"] for c in calibrations], float)
    d = np.array([c["damping_scale"] for c in calibrations], float)
    f = np.sqrt(s)
    spread = float(np.max(np.abs(f / np.median(f) - 1))) if f.size > 1 else 0.0
    tol = max(F0_TOL, 2 * spread)
    f_mid, d_mid = float(np.median(f)), float(np.median(d))
    return {"stiffness_scale": float(np.median(s)), "damping_scale": d_mid,
            "f0_factor": f_mid, "f0_spread": spread,
            "bounds": {"f0": [f_mid * (1 - tol), f_mid * (1 + tol)], "zeta": [d_mid / Z_TOL, d_mid * Z_TOL]},
            "runs": list(run_ids), "learned_at": now.isoformat()}


def bounds(calibration: dict | None):
    """``Bounds`` for ``diagnose_record`` from a calibrated version's baseline; None when not calibrated."""
    from service.diagnosis.calibrate import Bounds

    if not calibration or calibration.get("status") != "calibrated":
        return None
    b = calibration["bounds"]
    default = Bounds()
    # never wider than diagnose's own bounds
    f0 = (max(b["f0"][0], default.f0[0]), min(b["f0"][1], default.f0[1]))
    z = (max(b["zeta"][0], default.zeta[0]), min(b["zeta"][1], default.zeta[1]))
    return Bounds(f0=f0, zeta=z, aniso=default.aniso)


def calibrate_record(rec: dict, rig, probe_angles_deg=DEFAULT_PROBE_ANGLES) -> dict:
    """The calibration step of ``diagnose_record`` alone, on every band of one record (its dict),
    whose x, y probes point along ``probe_angles_deg``."""
    from service.diagnosis.calibrate import calibrate
    from service.diagnosis.diagnose import BAND_S, prepare_record
    from service.diagnosis.features import extract
    from service.diagnosis.model import Run, nominal_reduced

    t, x, y, phi, omega, fs, bands, _ = prepare_record(rec["t"], rec["x"], rec["y"], rec["key"], BAND_S,
                                                       probe_angles_deg=probe_angles_deg)
    run = Run(t, phi, omega, fs, bands)
    meas = extract(t, x, y, phi, omega, bands)
    return calibrate(run, meas, nominal_reduced(rig), np.ones(len(bands), bool)).to_dict()


def pending_count(calibration: dict | None) -> int | list[int] | None:
    """What a pending version waits for (N runs or run ids); None when not pending."""
    if not calibration or calibration.get("status") != "pending":
        return None
    return calibration.get("baseline_runs")
