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

from schemas.models import DEFAULT_PROBE_ANGLES
from service.diagnosis.calibrate import Bounds, Calibration, anisotropy_from_poles, calibrate, refit
from service.diagnosis.candidates import CAUSES, Candidate, fit_candidates, orbit_scale
from service.diagnosis.checks import check_amplitude, check_time, gap_mask, to_machine_axes
from service.diagnosis.features import Features, angle_from_key, extract, make_bands
from service.diagnosis.model import Run, apply_linear, nominal_reduced
from service.diagnosis.modes import stable_mode
from service.diagnosis.reduced import simulate
from service.diagnosis.resample import decimate, decimation_stages
from service.diagnosis.score import error, realisation_scales, residuals, split, summarise

__all__ = ["Diagnosis", "diagnose_record", "prepare_record", "thresholds", "GAIN_MIN", "DELTA_MIN", "FIT_RATIO", "CAND_RATIO"]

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


MIN_BANDS = 10    # fewest 2 s bands above 8 Hz (5 held out) a diagnosis is attempted on
HELD_REF = 12     # held-out bands of the shortest tuning record (~52 s run-up): thresholds hold from there


def thresholds(n_held: int) -> tuple[float, float]:
    """(gain_min, delta_min) for ``n_held`` held-out bands.

    The held-out error is a mean over bands, so its scatter between two runs of one machine grows
    as 1 / sqrt(n_held); the thresholds were tuned on records with >= ``HELD_REF`` held-out bands
    and are widened by sqrt(HELD_REF / n_held) below that (30 s healthy run-ups gave 2 false alarms
    in 5 with the fixed ones). Longer records keep the tuned values.
    """
    s = max(1.0, float(np.sqrt(HELD_REF / max(n_held, 1))))
    return GAIN_MIN * s, DELTA_MIN * s


def prepare_record(t, x, y, key, band_s, min_bands: int = MIN_BANDS, probe_angles_deg=DEFAULT_PROBE_ANGLES):
    """Checked, decimated record: (t, x, y, phi, omega, fs, bands, info). See :mod:`service.diagnosis.checks`.
    ``x``, ``y``: the two probes, at ``probe_angles_deg`` from the machine's x towards y."""
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    if not (t.shape == x.shape == y.shape == np.shape(key)) or t.ndim != 1:
        raise ValueError("t, x, y and key must be 1-D arrays of one length")
    x, y = to_machine_axes(x, y, probe_angles_deg)
    if t.size < 1000:
        raise ValueError(f"record too short: {t.size} samples (need >= 1000)")
    fs_in = check_time(t)
    gaps = gap_mask(x, y)
    if (~gaps).sum() < 1000:
        raise ValueError(f"only {(~gaps).sum()} finite x, y samples")
    check_amplitude(x[~gaps], y[~gaps], "m")
    key = np.nan_to_num(np.asarray(key, float), nan=0.0, posinf=0.0, neginf=0.0)
    phi, omega = angle_from_key(t, key)
    ok = np.isfinite(phi) & np.isfinite(omega)
    if ok.sum() < 1000:
        raise ValueError("no usable keyphasor: the shaft angle is unknown on most of the record")
    i0, i1 = np.flatnonzero(ok)[[0, -1]]
    sl = slice(i0, i1 + 1)
    t, x, y, phi, omega, gaps = t[sl], x[sl], y[sl], phi[sl], omega[sl], gaps[sl]
    # a sample with an unknown angle inside the keyed span: fill by interpolation
    bad = ~(np.isfinite(phi) & np.isfinite(omega))
    if bad.any():
        idx = np.arange(t.size)
        phi[bad] = np.interp(idx[bad], idx[~bad], phi[~bad])
        omega[bad] = np.interp(idx[bad], idx[~bad], omega[~bad])
    n_gap = int(gaps.sum())
    stages = decimation_stages(fs_in)
    q = int(np.prod(stages)) if stages else 1
    if stages:
        x, gx = decimate(x, gaps, stages)
        y, gy = decimate(y, gaps, stages)
        gaps = gx | gy
        t, phi, omega = t[::q][: x.size], phi[::q][: x.size], omega[::q][: x.size]
    x[gaps] = 0.0  # never read: the windows holding them are dropped below
    y[gaps] = 0.0
    fs = 1.0 / float(np.median(np.diff(t)))
    every = make_bands(t, omega, band_s)
    bands = make_bands(t, omega, band_s, valid=~gaps)
    info = {"fs_input_hz": fs_in, "fs_hz": fs, "decimation": q, "gap_samples_input": n_gap,
            "windows_dropped_nan": len(every) - len(bands), "probe_angles_deg": [float(v) for v in probe_angles_deg]}
    if len(bands) < min_bands:
        lost = f" ({info['windows_dropped_nan']} dropped for NaN gaps)" if info["windows_dropped_nan"] else ""
        raise ValueError(f"record too short: {len(bands)} usable {band_s:g} s speed bands above 8 Hz running speed{lost}; "
                         f"need at least {min_bands} ({min_bands * band_s:g} s of run-up or coastdown above 8 Hz)")
    return t, x, y, phi, omega, fs, bands, info


def _model_orbit_scale(run: Run, cal: Calibration) -> float:
    """A [m] of the calibrated fault-free model on the measured speed profile (no probe runout):
    the scale a fault's clearance or gap is sized against."""
    m = cal.model.with_(ecc=cal.model.ecc * cal.linear.alpha, sensor_noise=0.0)
    x, y = simulate(m, run.phi, run.omega, run.fs, seed=run.seed)
    return orbit_scale(x, y)


def _explain(cause: str, best: Candidate | None, cal: dict, res_nom: dict, cands: list[Candidate],
             gain_min: float = GAIN_MIN) -> str:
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
    if best is None:
        g = ranked[0].gain if ranked else 0.0
        lines.append(f"No extension reduces the held-out error significantly (best {g:+.2f}, threshold {gain_min:.2f}).")
    else:
        ps = ", ".join(f"{k} = {v:.4g}" for k, v in best.parameters.items())
        lines.append(f"Candidate {best.cause}: fitted {ps}; held-out error {best.heldout_error_before:.2f} -> "
                     f"{best.heldout_error_after:.2f} (gain {best.gain:.2f}).")
    return " ".join(lines)


BAND_S = 2.0      # [s] band length (1 s bands: 78.6 % instead of 89.3 % on the tuning set)
REFINE = False    # coordinate refinement after the grid (90.0 % instead of 90.7 % on the tuning set)
# absolute fit test (tuning set, 60 s records seed0 50000: healthy calibrated/yardstick 0.73-1.61
# in 12; the true candidate's after/yardstick 0.57-4.4 in 12 faulty cases; FE healthy 1.0, FE
# two-sided looseness 1.9-2.2)
FIT_RATIO = 1.8   # `none` only when the calibrated model's held-out error is <= this x the yardstick
CAND_RATIO = 6.0  # a named cause only when its candidate's held-out error is <= this x the yardstick
YARD_FLOOR = 0.4  # the yardstick is at least this (a perfect model scores ~0.4-0.7 on 2 s bands)
TIE = 0.12        # gains closer than this are a tie between a linear and a nonlinear explanation
HARMONIC_FAMILIES = ("H2", "H3", "nl", "dc")  # what only a nonlinear support produces
# relative advantage on the harmonic features that breaks such a tie: 0 until 24 Dec 2026; 0.05 on the
# two tuning sets with the second mode (reduced, seeds 50000+: 131 of 140 at 0 and at 0.05; FE seeds
# 11-13: 3 -> 5 of 8, two anisotropies whose looseness rival was 0.7-4 % lower in harmonics only)
HARMONIC_EDGE = 0.05


NONLINEAR_RIVALS = ("looseness", "preload")


def pick(gains: dict[str, float], harmonic: dict[str, float], edge: float = HARMONIC_EDGE) -> str | None:
    """The cause with the largest held-out gain; a near tie (within ``TIE``) between support_anisotropy
    (linear: it makes no harmonics) and looseness or preload (one-sided nonlinear supports that also
    soften or stiffen one direction) goes to the nonlinear one when its held-out harmonic error
    (2X, 3X, free-mode harmonics, centreline) is below the anisotropy's by more than ``edge``, since
    that is the signature the linear model cannot produce. ``harmonic`` holds the causes whose
    harmonic error is known; plain numbers, so a saved diagnosis can be replayed (bench/diagnose_fe.py)."""
    if not gains:
        return None
    best = max(gains, key=gains.get)
    if best != "support_anisotropy" or best not in harmonic:
        return best
    rivals = [c for c in gains if c in NONLINEAR_RIVALS and c in harmonic and gains[c] >= gains[best] - TIE
              and gains[c] >= GAIN_MIN and harmonic[c] < (1 - edge) * harmonic[best]]
    return max(rivals, key=gains.get) if rivals else best


def _choose(cands: list[Candidate], meas: Features, held: np.ndarray) -> Candidate | None:
    """:func:`pick` on the candidates (their harmonic errors on the held-out bands)."""
    harmonic = {c.cause: error(residuals(meas, c.features), held, HARMONIC_FAMILIES) for c in cands
                if c.features is not None and c.cause in ("support_anisotropy", *NONLINEAR_RIVALS)}
    name = pick({c.cause: c.gain for c in cands}, harmonic)
    return next((c for c in cands if c.cause == name), None)


def significant(gain: float, before: float, after: float, gain_min: float, delta_min: float) -> bool:
    """A candidate's held-out gain counts when it reaches ``gain_min`` and the error drops by ``delta_min``."""
    return gain >= gain_min and before - after >= delta_min


def verdict(named: str | None, after: float, *, worse_than_nominal: bool, candidate_below: float,
            calibrated_explains: bool) -> tuple[str, str]:
    """(cause, basis) from the significant candidate ``named`` (None: none is) and its held-out error
    ``after``: the calibration failed -> unexplained; a significant candidate that fits (``after`` within
    ``candidate_below``) is the cause, one that does not is unexplained; with none significant, ``none``
    when the calibrated model explains the record, else unexplained."""
    if worse_than_nominal:
        return "unexplained", "calibration"
    if named is not None:
        return (named, "candidate") if after <= candidate_below else ("unexplained", "candidate_misfit")
    return ("none", "calibrated") if calibrated_explains else ("unexplained", "no_model")


def _worst(res: dict, meas: Features, mod: Features, held: np.ndarray, n: int = 3) -> list[dict]:
    """The ``n`` feature families a model misses most on the held-out bands: where and by how much."""
    fam = summarise(res, meas, mod, held)["families"]
    top = sorted(fam.items(), key=lambda kv: -kv[1]["error"])[:n]
    return [{"feature": k, "error": v["error"], "worst_speed_rpm": v["worst_speed_rpm"],
             "worst_sigma": v["worst_sigma"], "direction": v["worst_direction"]} for k, v in top]


def _residual_text(items: list[dict]) -> str:
    return ", ".join(f"{r['feature']} (error {r['error']:.1f}, {r['worst_sigma']:+.1f} sigma at "
                     f"{r['worst_speed_rpm']:.0f} rpm, {r['direction']})" for r in items)


def diagnose_record(t, x, y, key, rig="seed-a", *, reference: dict | None = None, band_s: float = BAND_S,
                    seed: int = 12345, causes=CAUSES, keep_features: bool = True,
                    refine: bool = REFINE, bounds: Bounds | None = None, second_mode: bool = True,
                    probe_angles_deg=DEFAULT_PROBE_ANGLES) -> Diagnosis:
    """Diagnose one run (t [s], x, y [m], key pulses) against the rig's model. See module docstring.

    reference: optional healthy record ``{"t", "x", "y", "key"}`` of the same machine.
    bounds: calibration ranges relative to the nominal model (:class:`service.diagnosis.calibrate.Bounds`).
    second_mode: the model also carries the rig's second bending pair's 1X
    (:func:`service.diagnosis.model.nominal_reduced`; the default since 24 Dec 2026, #14; False: one mode).
    probe_angles_deg: the measuring directions of the probes giving ``x`` and ``y`` [deg from the
    machine's horizontal x towards its vertical y], e.g. (45, 135) for API 670 probes at +-45 deg from
    the vertical; the reference run is taken to have the same probes
    (:func:`service.diagnosis.checks.to_machine_axes`).
    """
    bounds = Bounds() if bounds is None else bounds
    t, x, y, phi, omega, fs, bands, prep = prepare_record(t, x, y, key, band_s, probe_angles_deg=probe_angles_deg)
    run = Run(t, phi, omega, fs, bands, seed=seed)
    meas = extract(t, x, y, phi, omega, bands, spectra_every=max(1, len(bands) // 6), keep_residual=True)
    mode = stable_mode(meas.resid, fs, meas.f_rot)
    meas.resid = None
    prep["first_mode"] = {"f_hz": {c: float(v) for c, v in zip("xy", mode["f_hz"])},
                          "se_hz": {c: float(v) for c, v in zip("xy", mode["se_hz"])},
                          "bands": {c: int(v) for c, v in zip("xy", mode["bands"])},
                          "method": "AR poles stable across orders 4-12 (service.diagnosis.modes)"}
    nominal = nominal_reduced(rig, second_mode)
    nom_feat = run.features(nominal)
    fit, held = split(len(bands))
    if reference is not None:
        rt, rx, ry, rphi, romega, rfs, rbands, _ = prepare_record(reference["t"], reference["x"], reference["y"],
                                                                  reference["key"], band_s,
                                                                  probe_angles_deg=probe_angles_deg)
        rrun = Run(rt, rphi, romega, rfs, rbands, seed=seed)
        rmeas = extract(rt, rx, ry, rphi, romega, rbands)
        rcal = calibrate(rrun, rmeas, nominal, np.ones(len(rbands), bool), bounds)
        # per-direction stiffness from the healthy run's pole split, frozen with stiffness and damping;
        # unbalance and runout are per run
        base = rcal.model.with_(aniso=anisotropy_from_poles(rmeas, bounds.aniso))
        model, lin, feat = refit(run, meas, base, fit, stiffness=False)
        cal = Calibration(model, lin, feat, nominal, rcal.stiffness_scale, rcal.damping_scale,
                          complex(model.ecc / nominal.ecc) * lin.alpha, rcal.at_bound)
    else:
        cal = calibrate(run, meas, nominal, fit, bounds)
    # how far two runs of the calibrated machine differ by noise alone: the yardstick of the
    # noise-driven features from here on (see service.diagnosis.score)
    second = run.features(cal.model, seed=seed + 1)
    meas.scales = realisation_scales(second, cal.features)
    res_nom = summarise(residuals(meas, nom_feat), meas, nom_feat)
    cal_dict = cal.to_dict()
    cal_dict["realisation_sd"] = {k: [float(v) for v in a] for k, a in meas.scales.items()}
    e_cal = error(residuals(meas, cal.features), held)
    e_nom = error(residuals(meas, nom_feat), held)
    cal_dict["heldout_error"] = e_cal
    cal_dict["nominal_heldout_error"] = e_nom
    # failed: worse than the nominal model by more than the held-out error's own scatter
    cal_dict["worse_than_nominal"] = bool(e_cal > e_nom + max(DELTA_MIN, 0.1 * e_nom))
    cal_dict["reference"] = reference is not None
    # absolute fit test: what a perfect model scores on this record, a second noise realisation of
    # the calibrated model against the first (same yardstick as the measurement)
    twin = apply_linear(second, cal.linear)
    twin.scales = meas.scales
    e_noise = error(residuals(twin, cal.features), held)
    yard = FIT_RATIO * max(e_noise, YARD_FLOOR)
    cand_yard = CAND_RATIO * max(e_noise, YARD_FLOOR)
    A = _model_orbit_scale(run, cal)
    cal_dict["orbit_scale_um"] = A * 1e6
    cands = fit_candidates(run, meas, cal, fit, held, causes, A=A, refine=refine)
    best = _choose(cands, meas, held)
    g_min, d_min = thresholds(int(held.sum()))
    is_sig = best is not None and significant(best.gain, best.heldout_error_before, best.heldout_error_after,
                                              g_min, d_min)
    gain = best.gain if is_sig else (max(0.0, best.gain) if best else 0.0)
    fitinfo = {"noise_yardstick_error": e_noise, "yardstick_floor": YARD_FLOOR, "fit_ratio": FIT_RATIO,
               "explained_below": yard, "candidate_ratio": CAND_RATIO, "candidate_explained_below": cand_yard,
               "calibrated_explains": bool(e_cal <= yard)}
    cause, why = verdict(best.cause if is_sig else None, best.heldout_error_after if is_sig else np.inf,
                         worse_than_nominal=cal_dict["worse_than_nominal"], candidate_below=cand_yard,
                         calibrated_explains=fitinfo["calibrated_explains"])
    misfit_of = best if (is_sig and best.features is not None) else None
    ref_feat = misfit_of.features if misfit_of is not None else cal.features
    fitinfo["residuals"] = _worst(residuals(meas, ref_feat), meas, ref_feat, held)
    fitinfo["residuals_of"] = misfit_of.cause if misfit_of is not None else "calibrated"
    expl = _explain(cause, best if is_sig else None, cal_dict, res_nom, cands, g_min)
    expl = _explain_fit(expl, cause, why, cal_dict, fitinfo, best, prep)
    d = Diagnosis(cause=cause, gain=float(gain), explanation=expl, residuals_nominal=res_nom,
                  calibration=cal_dict, candidates=cands,
                  info={"bands": len(bands), "fs_hz": fs, "model_evaluations": run.evaluations,
                        "split": "alternate 2 s speed bands: even fit, odd held out",
                        "gain_min": g_min, "delta_min": d_min, "fit": fitinfo, "verdict_basis": why,
                        "input": prep,
                        "second_mode": ({"f2_hz": nominal.f2, "zeta2": nominal.zeta2, "split2": nominal.split2,
                                         "e2_over_e": abs(nominal.mode2)} if nominal.has_second_mode else None)})
    if keep_features:
        d.meas, d.nominal, d.calibrated = meas, nom_feat, cal.features
        d.extended = best.features if is_sig else None
    if not keep_features:
        for c in cands:
            c.features = None
    return d


def _explain_fit(text: str, cause: str, why: str, cal: dict, fit: dict, best, prep: dict) -> str:
    """Sentences on the input, the calibration's own test and the absolute fit test."""
    s = []
    fm = prep.get("first_mode")
    if fm and np.isfinite(fm["f_hz"]["x"]) and np.isfinite(fm["f_hz"]["y"]):
        s.append(f"First mode from the record (stable across AR orders): {fm['f_hz']['x']:.1f} +- {fm['se_hz']['x']:.1f} Hz (x), "
                 f"{fm['f_hz']['y']:.1f} +- {fm['se_hz']['y']:.1f} Hz (y); model {cal['nominal_f0_hz']:.1f} Hz nominal, "
                 f"{cal['f0_hz']:.1f} Hz calibrated.")
    if prep.get("decimation", 1) > 1:
        s.append(f"Record decimated x{prep['decimation']} ({prep['fs_input_hz']:.0f} -> {prep['fs_hz']:.0f} Hz).")
    if prep.get("windows_dropped_nan"):
        s.append(f"{prep['windows_dropped_nan']} window(s) dropped for NaN gaps ({prep['gap_samples_input']} samples).")
    if cal.get("at_bound"):
        s.append("Calibration at its bounds: " + "; ".join(cal["at_bound"]) + ".")
    res = _residual_text(fit["residuals"])
    if why == "calibration":
        s.append(f"WARNING: the calibrated model is worse on held-out data than the nominal one "
                 f"({cal['heldout_error']:.2f} against {cal['nominal_heldout_error']:.2f}): the calibration failed and "
                 f"no verdict can rest on it: unexplained. Largest residuals of the calibrated model: {res}.")
    elif why == "candidate_misfit":
        s.append(f"{best.cause} is the best candidate but does not explain the record either (held-out error "
                 f"{best.heldout_error_after:.2f} > {fit['candidate_explained_below']:.2f}, {CAND_RATIO:g} x the noise "
                 f"yardstick {max(fit['noise_yardstick_error'], YARD_FLOOR):.2f}): unexplained. Largest residuals: {res}.")
    elif why == "no_model":
        s.append(f"Neither the calibrated model (held-out error {cal['heldout_error']:.2f} > {fit['explained_below']:.2f}, "
                 f"{FIT_RATIO:g} x the noise yardstick {max(fit['noise_yardstick_error'], YARD_FLOOR):.2f}) "
                 "nor any candidate explains "
                 f"the record: unexplained. Largest residuals: {res}.")
    elif why == "calibrated":
        s.append(f"Absolute fit: the calibrated nominal model explains the record (held-out error {cal['heldout_error']:.2f} "
                 f"within {fit['explained_below']:.2f}, {FIT_RATIO:g} x the noise yardstick "
                 f"{max(fit['noise_yardstick_error'], YARD_FLOOR):.2f}).")
    else:
        s.append(f"Absolute fit: {best.cause} leaves a held-out error of {best.heldout_error_after:.2f} "
                 f"({best.heldout_error_after / max(fit['noise_yardstick_error'], YARD_FLOOR):.1f} x the noise yardstick; "
                 f"accepted up to {CAND_RATIO:g} x); remaining residuals: {res}.")
    return " ".join([text] + s)
