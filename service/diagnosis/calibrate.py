"""Baseline calibration: stiffness scale, damping, unbalance (and probe runout, noise levels).

An ordinary parameter mismatch must not be reported as a malfunction, so before any candidate is
tried the nominal model is calibrated on the fit bands:

1. sensor noise from the measured residual PSD floor S0 (top 30 % of the band): sd = sqrt(S0 fs / 2);
2. stiffness scale: f0 <- f0 median(f_meas) / median(f_mod) over both directions (f ~ sqrt(k));
3. unbalance (complex scale alpha) and runout vectors by weighted linear least squares
   (:func:`service.diagnosis.model.fit_linear`), then re-simulated with e <- alpha e;
4. force noise: scaled by median(rms_meas / rms_mod) of the harmonic-free residual over the
   lower half of the speed range (a self-excited whirl would inflate the upper half);
5. damping: a 1-D search of zeta on the 1X, pole-frequency and damping features (x0.6, 1, 1.6
   and, when off that grid, zeta_model x median(zeta_meas / zeta_model) of the pole damping, then
   x0.8 / x1.25 about the best; the force noise follows as sqrt(zeta) so the noise-driven rms is
   kept, or is held: see ``FOLLOW_EDGE``); when the best lies at an end of that grid the search walks
   on in steps of x1.6 while the error drops, up to the bounds.

Bounds (:class:`Bounds`, relative to the nominal model): first-mode frequency x0.7-1.3 (stiffness
x0.49-1.69), damping x0.1-x20 (a real rig's measured zeta ~0.05 is x7.6 the FE model's 0.0066).
A parameter that the data push against a bound stays at the bound and is listed in
``Calibration.at_bound``: the report then says that the calibration could not reach the machine.
With a healthy reference (:func:`anisotropy_from_poles`) the stiffness is also calibrated per
direction (the pole split of the healthy run) and frozen with the rest.

Returns the calibrated model, its linear terms and features, and what was changed (for the report).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.diagnosis.features import Features
from service.diagnosis.model import Linear, Run, apply_linear, fit_linear
from service.diagnosis.reduced import Reduced
from service.diagnosis.score import error, realisation_scales, residuals

# the sqrt(zeta) search replaces the held-noise one only when it fits the fit bands 25 % better:
# on one FE healthy record the two differed by -18 % on the fit and +24 % on the held-out bands
# (noise), while at a real rig's damping (x7.6) the held-noise search is 4x worse
FOLLOW_EDGE = 0.75
DAMPING_FAMILIES = ("H1", "f", "zeta", "noise")  # what the damping search fits

__all__ = ["Bounds", "Calibration", "calibrate", "refit", "anisotropy_from_poles"]


@dataclass(frozen=True)
class Bounds:
    """Calibration ranges relative to the nominal model: f0 factor, zeta factor, |aniso| max."""

    f0: tuple[float, float] = (0.7, 1.3)
    zeta: tuple[float, float] = (0.1, 20.0)
    aniso: float = 0.3


@dataclass
class Calibration:
    model: Reduced
    linear: Linear
    features: Features            # calibrated model features (linear terms applied)
    nominal: Reduced
    stiffness_scale: float
    damping_scale: float
    unbalance_scale: complex
    at_bound: tuple = ()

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
            "stiffness_ratio_kx_ky": (1 + m.aniso) / (1 - m.aniso),
            "at_bound": list(self.at_bound),
        }


def _c(v: complex) -> dict:
    return {"amplitude": abs(v) * 1e6, "phase_deg": float(np.degrees(np.angle(v)))}


def _median_ratio(a: np.ndarray, b: np.ndarray) -> float:
    ok = np.isfinite(a) & np.isfinite(b) & (b > 0)
    return float(np.median(a[ok] / b[ok])) if ok.sum() >= 3 else 1.0


def refit(run: Run, meas: Features, model: Reduced, mask: np.ndarray, *, stiffness: bool = True,
          iterations: int = 2, tol_f: float = 0.002, tol_alpha: float = 0.03,
          stiffness_mask: np.ndarray | None = None,
          f0_range: tuple[float, float] | None = None) -> tuple[Reduced, Linear, Features]:
    """Re-adjust f0 (when ``stiffness``) and the unbalance of ``model`` on ``mask``; linear terms fitted.

    ``stiffness_mask`` restricts the bands the stiffness ratio is taken from (default ``mask``).
    A re-simulation happens only when f0 moves by more than ``tol_f`` or alpha by more than
    ``tol_alpha`` (relative); otherwise alpha stays a linear factor on the model's features.
    ``f0_range`` [Hz]: f0 is clipped to it.
    """
    feat = run.features(model)
    for _ in range(iterations):
        changed = False
        if stiffness:
            sm = mask if stiffness_mask is None else stiffness_mask
            r = _median_ratio(meas.f[:, sm].ravel(), feat.f[:, sm].ravel())
            f0 = model.f0 * r
            if f0_range is not None:
                f0 = float(np.clip(f0, *f0_range))
            if abs(f0 / model.f0 - 1) > tol_f:
                model = model.with_(f0=f0)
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


def calibrate(run: Run, meas: Features, nominal: Reduced, mask: np.ndarray,
              bounds: Bounds = Bounds()) -> Calibration:
    """Calibrate ``nominal`` on the bands in ``mask`` within ``bounds`` (see the module docstring)."""
    f0_range = (nominal.f0 * bounds.f0[0], nominal.f0 * bounds.f0[1])
    z_range = (nominal.zeta * bounds.zeta[0], nominal.zeta * bounds.zeta[1])
    fl = np.nanmedian(meas.floor[:, mask])
    model = nominal.with_(sensor_noise=float(np.sqrt(max(fl, 0.0) * run.fs / 2)))
    model, lin, feat = refit(run, meas, model, mask, f0_range=f0_range)
    low = mask & (meas.omega <= np.median(meas.omega))  # a self-excited whirl lives at high speed
    r = _median_ratio(meas.rms[:, low].ravel(), feat.rms[:, low].ravel())
    if abs(r - 1) > 0.05:
        model = model.with_(force_noise=model.force_noise * r)
    # two damping searches: with the force noise held (the noise-driven rms then anchors zeta near
    # the model's) and with it following sqrt(zeta) (the noise-driven rms kept; reaches a real rig's
    # x7.6); the second is kept when its fit-band error over all feature families is FOLLOW_EDGE x
    # the first's or lower, each judged
    # with its own realisation spread as the yardstick of the noise-driven features (as the
    # held-out scoring does: service.diagnosis.score.realisation_scales)
    best = None
    own_scales = meas.scales
    for follow in (False, True):
        m, _, _ = _damping_search(run, meas, model, mask, z_range, f0_range, follow)
        r = _median_ratio(meas.rms[:, low].ravel(), run.features(m).rms[:, low].ravel())
        if abs(r - 1) > 0.05:  # the damping changed the noise-driven response: rescale the force noise
            m = m.with_(force_noise=m.force_noise * r)
        m, lin, feat = refit(run, meas, m, mask, f0_range=f0_range)
        meas.scales = realisation_scales(run.features(m, seed=run.seed + 1), feat)
        e = error(residuals(meas, feat), mask)
        meas.scales = own_scales
        if best is None or e < FOLLOW_EDGE * best[0]:
            best = (e, m, lin, feat)
    _, model, lin, feat = best
    want = _median_ratio(meas.f[:, mask].ravel(), feat.f[:, mask].ravel()) * model.f0
    at = []
    if want < f0_range[0] * 1.001 or want > f0_range[1] * 0.999:
        at.append(f"first-mode frequency: the poles ask for {want:.1f} Hz, bound {f0_range[0]:.1f}-{f0_range[1]:.1f} Hz")
    if model.zeta <= z_range[0] * 1.0001 or model.zeta >= z_range[1] * 0.9999:
        at.append(f"damping: zeta {model.zeta:.4f} at the bound {z_range[0]:.4f}-{z_range[1]:.4f}")
    return Calibration(model=model, linear=lin, features=feat, nominal=nominal,
                       stiffness_scale=(model.f0 / nominal.f0) ** 2, damping_scale=model.zeta / nominal.zeta,
                       unbalance_scale=complex(model.ecc / nominal.ecc) * lin.alpha, at_bound=tuple(at))


def _damping_search(run: Run, meas: Features, model: Reduced, mask: np.ndarray, z_range, f0_range,
                    follow: bool) -> tuple[Reduced, Linear, Features]:
    """1-D search of zeta on DAMPING_FAMILIES (module docstring, step 5); ``follow``: the force
    noise follows sqrt(zeta) (white force noise drives an rms ~ sigma / sqrt(zeta)), and the
    pole-damping start is tried as well."""
    def trial(base: Reduced, zeta: float):
        zeta = float(np.clip(zeta, *z_range))
        m = base.with_(zeta=zeta, force_noise=base.force_noise * (np.sqrt(zeta / base.zeta) if follow else 1.0))
        m, lin_, feat_ = refit(run, meas, m, mask, iterations=1, f0_range=f0_range)
        return error(residuals(meas, feat_), mask, DAMPING_FAMILIES), m, lin_, feat_

    z_m = model.zeta
    zs = [z_m * sc for sc in (0.6, 1.0, 1.6)]
    if follow:
        # where the poles put it: model zeta x median(measured / model pole damping) (one
        # estimator for both, so its bias on 2 s bands cancels)
        feat = run.features(model)
        z_p = float(np.clip(z_m * _median_ratio(meas.zeta[:, mask].ravel(), feat.zeta[:, mask].ravel()), *z_range))
        if min(abs(np.log(z_p / z)) for z in zs) > np.log(1.3):
            zs.append(z_p)
    zs.sort()
    tried = [trial(model, z) for z in zs]
    k = int(np.argmin([e for e, *_ in tried]))
    best = tried[k]
    if k in (0, len(zs) - 1):  # at an end of the tried values: walk on while the error drops
        step = 1.6 if k else 1 / 1.6
        while z_range[0] * 1.0001 < best[1].zeta < z_range[1] * 0.9999:
            nxt = trial(best[1], best[1].zeta * step)
            if not nxt[0] < best[0]:
                break
            best = nxt
    e0, m0, lin0, feat0 = best
    for scale in (0.8, 1.25):
        e, m2, lin2, feat2 = trial(m0, m0.zeta * scale)
        if e < e0:
            e0, m0, lin0, feat0 = e, m2, lin2, feat2
    return m0, lin0, feat0


def anisotropy_from_poles(meas: Features, max_abs: float = 0.3) -> float:
    """a of the reduced model ((1 + a) / (1 - a) = kx / ky) from the median pole split fx, fy of a
    healthy run: a = (fx^2 - fy^2) / (fx^2 + fy^2), clipped to +-``max_abs``; 0 without poles."""
    fx, fy = np.nanmedian(meas.f[0]) if np.isfinite(meas.f[0]).any() else np.nan, \
        np.nanmedian(meas.f[1]) if np.isfinite(meas.f[1]).any() else np.nan
    if not (np.isfinite(fx) and np.isfinite(fy)):
        return 0.0
    return float(np.clip((fx**2 - fy**2) / (fx**2 + fy**2), -max_abs, max_abs))
