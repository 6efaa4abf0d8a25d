"""Baseline calibration: stiffness scale, damping, unbalance (and probe runout, noise levels).

An ordinary parameter mismatch must not be reported as a malfunction, so before any candidate is
tried the nominal model is calibrated on the fit bands:

1. sensor noise from the measured residual PSD floor S0 (top 30 % of the band): sd = sqrt(S0 fs / 2);
2. stiffness scale: f0 <- f0 median(f_meas) / median(f_mod) over both directions (f ~ sqrt(k));
3. unbalance (complex scale alpha) and runout vectors by weighted linear least squares
   (:func:`service.diagnosis.model.fit_linear`), then re-simulated with e <- alpha e;
4. force noise: scaled by median(rms_meas / rms_mod) of the harmonic-free residual over the
   lower half of the speed range (a self-excited whirl would inflate the upper half);
5. damping: a 1-D search of zeta on the 1X, pole-frequency and damping features.

Returns the calibrated model, its linear terms and features, and what was changed (for the report).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.diagnosis.features import Features
from service.diagnosis.model import Linear, Run, apply_linear, fit_linear
from service.diagnosis.reduced import Reduced
from service.diagnosis.score import error, residuals

__all__ = ["Calibration", "calibrate", "refit"]


@dataclass
class Calibration:
    model: Reduced
    linear: Linear
    features: Features            # calibrated model features (linear terms applied)
    nominal: Reduced
    stiffness_scale: float
    damping_scale: float
    unbalance_scale: complex

    def to_dict(self) -> dict:
        m = self.model
        return {
            "stiffness_scale": self.stiffness_scale,
            "damping_scale": self.damping_scale,
            "unbalance_scale": abs(self.unbalance_scale),
            "unbalance_phase_deg": float(np.degrees(np.angle(self.unbalance_scale))),
            "f0_hz": m.f0, "zeta": m.zeta,
            "nominal_f0_hz": self.nominal.f0, "nominal_zeta": self.nominal.zeta,
            "runout_1x_um": {c: _c(v) for c, v in zip("xy", self.linear.R1)},
            "runout_2x_um": {c: _c(v) for c, v in zip("xy", self.linear.R2)},
            "sensor_noise_um": m.sensor_noise * 1e6,
            "force_noise": m.force_noise,
        }


def _c(v: complex) -> dict:
    return {"amplitude": abs(v) * 1e6, "phase_deg": float(np.degrees(np.angle(v)))}


def _median_ratio(a: np.ndarray, b: np.ndarray) -> float:
    ok = np.isfinite(a) & np.isfinite(b) & (b > 0)
    return float(np.median(a[ok] / b[ok])) if ok.sum() >= 3 else 1.0


def refit(run: Run, meas: Features, model: Reduced, mask: np.ndarray, *, stiffness: bool = True,
          iterations: int = 2, tol_f: float = 0.002, tol_alpha: float = 0.03,
          stiffness_mask: np.ndarray | None = None) -> tuple[Reduced, Linear, Features]:
    """Re-adjust f0 (when ``stiffness``) and the unbalance of ``model`` on ``mask``; linear terms fitted.

    ``stiffness_mask`` restricts the bands the stiffness ratio is taken from (default ``mask``).
    A re-simulation happens only when f0 moves by more than ``tol_f`` or alpha by more than
    ``tol_alpha`` (relative); otherwise alpha stays a linear factor on the model's features.
    """
    feat = run.features(model)
    for _ in range(iterations):
        changed = False
        if stiffness:
            sm = mask if stiffness_mask is None else stiffness_mask
            r = _median_ratio(meas.f[:, sm].ravel(), feat.f[:, sm].ravel())
            if abs(r - 1) > tol_f:
                model = model.with_(f0=model.f0 * r)
                changed = True
        lin = fit_linear(meas, feat, mask)
        if abs(lin.alpha - 1) > tol_alpha:
            model = model.with_(ecc=model.ecc * lin.alpha)
            changed = True
        if not changed:
            break
        feat = run.features(model)
    lin = fit_linear(meas, feat, mask)
    return model, lin, apply_linear(feat, lin)


def calibrate(run: Run, meas: Features, nominal: Reduced, mask: np.ndarray) -> Calibration:
    """Calibrate ``nominal`` on the bands in ``mask`` (see the module docstring)."""
    fl = np.nanmedian(meas.floor[:, mask])
    model = nominal.with_(sensor_noise=float(np.sqrt(max(fl, 0.0) * run.fs / 2)))
    model, lin, feat = refit(run, meas, model, mask)
    low = mask & (meas.omega <= np.median(meas.omega))  # a self-excited whirl lives at high speed
    r = _median_ratio(meas.rms[:, low].ravel(), feat.rms[:, low].ravel())
    if abs(r - 1) > 0.05:
        model = model.with_(force_noise=model.force_noise * r)
    fams = ("H1", "f", "zeta", "noise")
    best = None
    z0 = model.zeta
    for scale in (0.6, 1.0, 1.6):
        m = model.with_(zeta=z0 * scale)
        m, lin, feat = refit(run, meas, m, mask, iterations=1)
        e = error(residuals(meas, feat), mask, fams)
        if best is None or e < best[0]:
            best = (e, m, lin, feat)
    e0, model, lin, feat = best
    for scale in (0.8, 1.25):
        m = model.with_(zeta=model.zeta * scale)
        m2, lin2, feat2 = refit(run, meas, m, mask, iterations=1)
        e = error(residuals(meas, feat2), mask, fams)
        if e < e0:
            e0, model, lin, feat = e, m2, lin2, feat2
    r = _median_ratio(meas.rms[:, low].ravel(), feat.rms[:, low].ravel())
    if abs(r - 1) > 0.05:  # the damping changed the noise-driven response: rescale the force noise
        model = model.with_(force_noise=model.force_noise * r)
    model, lin, feat = refit(run, meas, model, mask)
    return Calibration(model=model, linear=lin, features=feat, nominal=nominal,
                       stiffness_scale=(model.f0 / nominal.f0) ** 2, damping_scale=model.zeta / nominal.zeta,
                       unbalance_scale=complex(model.ecc / nominal.ecc) * lin.alpha)
