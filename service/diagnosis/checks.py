"""Input checks of a probe record before any diagnosis: units, time base, gaps, length.

A record that contradicts what it claims is refused with a message that names the problem, not
with an error from deep inside the AR code:

* units (:func:`to_metres`, :func:`check_amplitude`): x, y are converted from ``m|mm|um|mil`` to
  metres; the rms about the median (the probe gap drops out) must then lie within
  [``RMS_MIN``, ``RMS_MAX``] = [5 nm, 1 mm]. A proximity probe resolves ~0.1 um and the radial
  clearance of a small rotor's bearings is well under a millimetre, so a 20 um orbit given in um
  but read as metres (rms 20 "m") or a record in metres declared as um (rms 2e-11 m) is refused;
* time base (:func:`check_time`): finite, strictly increasing and uniform (every sample interval
  within ``DT_TOL`` = 1 % of the median): the AR model and the order fit assume a fixed rate;
* gaps (:func:`gap_mask`): non-finite x or y samples are not an error; the diagnosis drops the
  2 s windows they touch and reports how many;
* probe orientation (:func:`to_machine_axes`): two probes at any given angles (API 670 mounts them
  at +-45 deg from the vertical) are resolved into the machine's x (horizontal) and y (vertical),
  the axes of the model and its catalog (a vertical looseness, a preload direction).
"""
from __future__ import annotations

import numpy as np

from schemas.models import DEFAULT_PROBE_ANGLES, probe_angles_problem

__all__ = ["UNITS", "RMS_MIN", "RMS_MAX", "DT_TOL", "to_metres", "check_amplitude", "check_time", "gap_mask",
           "to_machine_axes"]

UNITS = {"m": 1.0, "mm": 1e-3, "um": 1e-6, "mil": 25.4e-6}  # metres per unit
RMS_MIN = 5e-9   # [m] below a proximity probe's resolution
RMS_MAX = 1e-3   # [m] beyond any small rotor's bearing clearance
DT_TOL = 0.01    # relative deviation of a sample interval from the median that is still uniform


def to_metres(v, units: str) -> np.ndarray:
    """``v`` [units] -> [m]; units one of ``UNITS``."""
    if units not in UNITS:
        raise ValueError(f"unknown units {units!r}: one of {', '.join(UNITS)}")
    return np.asarray(v, float) * UNITS[units]


def _rms(v: np.ndarray) -> float:
    v = v[np.isfinite(v)]
    return float(np.sqrt(np.mean((v - np.median(v)) ** 2))) if v.size else float("nan")


def check_amplitude(x_m, y_m, units: str = "m") -> float:
    """Raise ValueError when the displacement rms [m] of x, y (already in metres) is implausible.

    ``units`` is what the record was declared in (for the message). Returns the larger rms [m].
    """
    r = max(_rms(np.asarray(x_m, float)), _rms(np.asarray(y_m, float)))
    if not np.isfinite(r):
        raise ValueError("x and y hold no finite sample")
    if RMS_MIN <= r <= RMS_MAX:
        return r
    seen = r / UNITS[units]
    fits = [u for u, k in UNITS.items() if u != units and RMS_MIN <= seen * k <= RMS_MAX]
    hint = f" (as {' or '.join(fits)} it would be plausible)" if fits else ""
    raise ValueError(
        f"amplitude contradicts --units {units}: shaft displacement rms {seen:.3g} {units} = {r:.3g} m, "
        f"outside the plausible {RMS_MIN:.0e} .. {RMS_MAX:.0e} m for a shaft probe{hint}")


def check_time(t) -> float:
    """Raise ValueError unless t [s] is finite, increasing and uniform; returns the sample rate [Hz]."""
    t = np.asarray(t, float)
    if t.ndim != 1 or t.size < 2:
        raise ValueError("t must be a 1-D array of at least 2 samples")
    if not np.all(np.isfinite(t)):
        raise ValueError(f"t has {int((~np.isfinite(t)).sum())} non-finite value(s): the time base must be complete")
    dt = np.diff(t)
    if np.any(dt <= 0):
        i = int(np.flatnonzero(dt <= 0)[0])
        raise ValueError(f"t is not strictly increasing (at sample {i + 1}, t = {t[i + 1]:.6g} s)")
    med = float(np.median(dt))
    dev = np.abs(dt / med - 1)
    if dev.max() > DT_TOL:
        i = int(np.argmax(dev))
        raise ValueError(
            f"non-uniform t: the sample interval at t = {t[i]:.6g} s is {dt[i]:.6g} s against a median of "
            f"{med:.6g} s ({dev[i] * 100:.1f} % off; at most {DT_TOL * 100:.0f} %): resample the record to a "
            "uniform rate (a missing stretch must be NaN samples, not a jump in t)")
    return 1.0 / med


def gap_mask(x, y) -> np.ndarray:
    """True where a sample of x or y is missing (NaN or inf)."""
    return ~(np.isfinite(np.asarray(x, float)) & np.isfinite(np.asarray(y, float)))


def to_machine_axes(p1, p2, angles_deg=DEFAULT_PROBE_ANGLES) -> tuple[np.ndarray, np.ndarray]:
    """x, y [as p1, p2] from two probe readings whose measuring directions are ``angles_deg`` [deg]
    from the machine's x towards its y (e.g. (45, 135) for API 670 probes at +-45 deg from the
    vertical; (0, 90): already x, y). Each probe reads the projection p_i = x cos a_i + y sin a_i;
    the 2 x 2 system is solved per sample. Refuses probes too close to parallel
    (:func:`schemas.models.probe_angles_problem`)."""
    a1, a2 = (float(v) for v in angles_deg)
    problem = probe_angles_problem(a1, a2)
    if problem is not None:
        raise ValueError(problem)
    r1, r2 = np.radians(a1), np.radians(a2)
    det = np.sin(r2 - r1)  # cos a1 sin a2 - sin a1 cos a2
    p1, p2 = np.asarray(p1, float), np.asarray(p2, float)
    if (a1, a2) == DEFAULT_PROBE_ANGLES:  # already x, y: bit for bit as before the angles existed
        return p1.copy(), p2.copy()
    x = (p1 * np.sin(r2) - p2 * np.sin(r1)) / det
    y = (p2 * np.cos(r1) - p1 * np.cos(r2)) / det
    return x, y
