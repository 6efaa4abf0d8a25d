"""Model vs measurement: what the simulation gets wrong, the cause, the extended model, the gain.

``diagnose_record(t, x, y, key, rig)`` sees only the probe record (t [s], x, y [m], keyphasor) and
the rig. Steps:

1. shaft angle and speed from the keyphasor; bands of 2 s above 8 Hz running speed;
2. features of the measurement and of the nominal model simulated along the same speed profile
   (:mod:`service.diagnosis.features`); residuals of the nominal model ("residuals_nominal");
3. baseline calibration on the fit bands (stiffness scale, damping, unbalance, runout, noise);
   a second noise realisation of the calibrated model then sets the yardstick of the
   noise-driven features (:func:`service.diagnosis.score.realisation_scales`);
4. every candidate of the catalog fitted on the fit bands, scored on the held-out bands;
5. the cause is the candidate with the largest held-out gain when that gain is significant
   (``gain >= GAIN_MIN`` and the held-out error drops by at least ``DELTA_MIN``); else ``none``.
   A near tie (within ``TIE``) between support_anisotropy and looseness/preload goes to the
   nonlinear candidate when it explains the held-out 2X/3X features clearly better
   (:func:`_choose`).

With ``reference`` (a healthy record of the same machine) the calibration is done on the
reference's bands instead and frozen: a change from the healthy state (e.g. a uniform stiffness
loss) then counts as a discrepancy rather than being absorbed by the stiffness scale.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from service.diagnosis.calibrate import Calibration, calibrate, refit
from service.diagnosis.candidates import CAUSES, Candidate, fit_candidates, orbit_scale
from service.diagnosis.features import Features, angle_from_key, extract, make_bands
from service.diagnosis.model import Run, nominal_reduced
from service.diagnosis.reduced import simulate
from service.diagnosis.score import error, realisation_scales, residuals, split, summarise

__all__ = ["Diagnosis", "diagnose_record", "GAIN_MIN", "DELTA_MIN"]

GAIN_MIN = 0.10   # relative held-out error reduction needed to name a cause
DELTA_MIN = 0.08  # absolute held-out error reduction (robust-loss units, ~1 for a perfect model)


@dataclass
class Diagnosis:
    cause: str
    gain: float
    explanation: str
    residuals_nominal: dict
    calibration: dict
    candidates: list[Candidate]
    meas: Features | None = field(default=None, repr=False)
    nominal: Features | None = field(default=None, repr=False)
    calibrated: Features | None = field(default=None, repr=False)
    extended: Features | None = field(default=None, repr=False)
    info: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "residuals_nominal": self.residuals_nominal,
            "calibration": self.calibration,
            "candidates": [c.to_dict() for c in self.candidates],
            "cause": self.cause,
            "gain": self.gain,
            "explanation": self.explanation,
            "info": self.info,
        }


def _prepare(t, x, y, key, band_s):
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    if not (t.shape == x.shape == y.shape == np.shape(key)) or t.ndim != 1:
        raise ValueError("t, x, y and key must be 1-D arrays of one length")
    if t.size < 1000:
        raise ValueError(f"record too short: {t.size} samples")
    phi, omega = angle_from_key(t, key)
    ok = np.isfinite(phi) & np.isfinite(omega) & np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 1000:
        raise ValueError("no usable keyphasor: the shaft angle is unknown on most of the record")
    i0, i1 = np.flatnonzero(ok)[[0, -1]]
    sl = slice(i0, i1 + 1)
    t, x, y, phi, omega = t[sl], x[sl], y[sl], phi[sl], omega[sl]
    # a sample with an unknown angle inside the keyed span: fill by interpolation
    bad = ~(np.isfinite(phi) & np.isfinite(omega))
    if bad.any():
        idx = np.arange(t.size)
        phi[bad] = np.interp(idx[bad], idx[~bad], phi[~bad])
        omega[bad] = np.interp(idx[bad], idx[~bad], omega[~bad])
    fs = 1.0 / float(np.median(np.diff(t)))
    bands = make_bands(t, omega, band_s)
    if len(bands) < 8:
        raise ValueError(f"only {len(bands)} speed bands above 8 Hz: need a run-up or coastdown of >= 16 s")
    return t, x, y, phi, omega, fs, bands


def _model_orbit_scale(run: Run, cal: Calibration) -> float:
    """A [m] of the calibrated fault-free model on the measured speed profile (no probe runout):
    the scale a fault's clearance or gap is sized against."""
    m = cal.model.with_(ecc=cal.model.ecc * cal.linear.alpha, sensor_noise=0.0)
    x, y = simulate(m, run.phi, run.omega, run.fs, seed=run.seed)
    return orbit_scale(x, y)


def _explain(cause: str, best: Candidate | None, cal: dict, res_nom: dict, cands: list[Candidate]) -> str:
    fam = res_nom.get("families", {})
    lines = []
    f = fam.get("f", {})
    if f:
        mx, my = f["measured_median_hz"]["x"], f["measured_median_hz"]["y"]
        sx, sy = f["model_median_hz"]["x"], f["model_median_hz"]["y"]
        lines.append(f"Nominal model: pole {sx:.1f} Hz (x) / {sy:.1f} Hz (y); measured {mx:.1f} Hz (x) / {my:.1f} Hz (y).")
    worst = sorted(((v["error"], k) for k, v in fam.items()), reverse=True)[:2]
    if worst:
        lines.append("Largest nominal residuals: " + ", ".join(
            f"{k} (error {e:.1f}, worst {fam[k]['worst_sigma']:+.1f} sigma at {fam[k]['worst_speed_rpm']:.0f} rpm, "
            f"direction {fam[k]['worst_direction']})" for e, k in worst) + ".")
    lines.append(f"Calibration: stiffness x{cal['stiffness_scale']:.3f}, damping x{cal['damping_scale']:.2f}, "
                 f"unbalance x{cal['unbalance_scale']:.2f} at {cal['unbalance_phase_deg']:+.0f} deg.")
    ranked = sorted(cands, key=lambda c: -c.gain)
    lines.append("Held-out gains: " + ", ".join(f"{c.cause} {c.gain:+.2f}" for c in ranked) + ".")
    if cause == "none":
        g = ranked[0].gain if ranked else 0.0
        lines.append(f"No extension reduces the held-out error significantly (best {g:+.2f} < {GAIN_MIN}): cause none; "
                     "the calibrated nominal model explains the record.")
    else:
        ps = ", ".join(f"{k} = {v:.4g}" for k, v in best.parameters.items())
        lines.append(f"Cause {cause}: fitted {ps}; held-out error {best.heldout_error_before:.2f} -> "
                     f"{best.heldout_error_after:.2f} (gain {best.gain:.2f}).")
    return " ".join(lines)


BAND_S = 2.0      # [s] band length (1 s bands: 78.6 % instead of 89.3 % on the tuning set)
REFINE = False    # coordinate refinement after the grid (90.0 % instead of 90.7 % on the tuning set)
TIE = 0.12        # gains closer than this are a tie between a linear and a nonlinear explanation
HARMONIC_FAMILIES = ("H2", "H3", "nl", "dc")  # what only a nonlinear support produces
HARMONIC_EDGE = 0.0  # relative advantage on the harmonic features that breaks such a tie


def _choose(cands: list[Candidate], meas: Features, held: np.ndarray) -> Candidate | None:
    """The candidate with the largest held-out gain; a near tie between support_anisotropy (linear:
    it makes no harmonics) and looseness or preload (one-sided nonlinear supports that also soften
    or stiffen one direction) goes to the nonlinear one when it explains the held-out harmonic
    features (2X, 3X, free-mode harmonics) clearly better, since that is the signature the linear model cannot produce."""
    if not cands:
        return None
    best = max(cands, key=lambda c: c.gain)
    if best.cause != "support_anisotropy" or best.features is None:
        return best

    def harm(c):
        return error(residuals(meas, c.features), held, HARMONIC_FAMILIES)

    h_best = harm(best)
    rivals = [c for c in cands if c.cause in ("looseness", "preload") and c.features is not None
              and c.gain >= best.gain - TIE and c.gain >= GAIN_MIN]
    rivals = [c for c in rivals if harm(c) < (1 - HARMONIC_EDGE) * h_best]
    return max(rivals, key=lambda c: c.gain) if rivals else best


def diagnose_record(t, x, y, key, rig="seed-a", *, reference: dict | None = None, band_s: float = BAND_S,
                    seed: int = 12345, causes=CAUSES, keep_features: bool = True,
                    refine: bool = REFINE) -> Diagnosis:
    """Diagnose one run (t [s], x, y [m], key pulses) against the rig's model. See module docstring.

    reference: optional healthy record ``{"t", "x", "y", "key"}`` of the same machine.
    """
    t, x, y, phi, omega, fs, bands = _prepare(t, x, y, key, band_s)
    run = Run(t, phi, omega, fs, bands, seed=seed)
    meas = extract(t, x, y, phi, omega, bands, spectra_every=max(1, len(bands) // 6))
    nominal = nominal_reduced(rig)
    nom_feat = run.features(nominal)
    fit, held = split(len(bands))
    if reference is not None:
        rt, rx, ry, rphi, romega, rfs, rbands = _prepare(reference["t"], reference["x"], reference["y"],
                                                          reference["key"], band_s)
        rrun = Run(rt, rphi, romega, rfs, rbands, seed=seed)
        rmeas = extract(rt, rx, ry, rphi, romega, rbands)
        rcal = calibrate(rrun, rmeas, nominal, np.ones(len(rbands), bool))
        # frozen stiffness and damping from the healthy run; unbalance and runout are per run
        model, lin, feat = refit(run, meas, rcal.model, fit, stiffness=False)
        cal = Calibration(model, lin, feat, nominal, rcal.stiffness_scale, rcal.damping_scale,
                          complex(model.ecc / nominal.ecc) * lin.alpha)
    else:
        cal = calibrate(run, meas, nominal, fit)
    # how far two runs of the calibrated machine differ by noise alone: the yardstick of the
    # noise-driven features from here on (see service.diagnosis.score)
    meas.scales = realisation_scales(run.features(cal.model, seed=seed + 1), cal.features)
    res_nom = summarise(residuals(meas, nom_feat), meas, nom_feat)
    cal_dict = cal.to_dict()
    cal_dict["realisation_sd"] = {k: [float(v) for v in a] for k, a in meas.scales.items()}
    cal_dict["heldout_error"] = error(residuals(meas, cal.features), held)
    cal_dict["nominal_heldout_error"] = error(residuals(meas, nom_feat), held)
    cal_dict["reference"] = reference is not None
    A = _model_orbit_scale(run, cal)
    cal_dict["orbit_scale_um"] = A * 1e6
    cands = fit_candidates(run, meas, cal, fit, held, causes, A=A, refine=refine)
    best = _choose(cands, meas, held)
    significant = best is not None and best.gain >= GAIN_MIN and \
        (best.heldout_error_before - best.heldout_error_after) >= DELTA_MIN
    cause = best.cause if significant else "none"
    gain = best.gain if significant else (max(0.0, best.gain) if best else 0.0)
    expl = _explain(cause, best if significant else None, cal_dict, res_nom, cands)
    d = Diagnosis(cause=cause, gain=float(gain), explanation=expl, residuals_nominal=res_nom,
                  calibration=cal_dict, candidates=cands,
                  info={"bands": len(bands), "fs_hz": fs, "model_evaluations": run.evaluations,
                        "split": "alternate 2 s speed bands: even fit, odd held out",
                        "gain_min": GAIN_MIN, "delta_min": DELTA_MIN})
    if keep_features:
        d.meas, d.nominal, d.calibrated = meas, nom_feat, cal.features
        d.extended = best.features if significant else None
    if not keep_features:
        for c in cands:
            c.features = None
    return d
