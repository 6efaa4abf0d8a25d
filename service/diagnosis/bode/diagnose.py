"""Model against a measured 1X Bode: poles from the measurement, the model's beside them, the
residuals, catalog extensions fitted on part of the speed range and scored on the rest, the cause.

``diagnose_bode(rpm, H, rig)`` sees the measured 1X (one probe, x direction of the rig's probe
node) and the rig. Steps:

1. the Bode is averaged in 10 rpm bins up to ``max_rpm`` (a dwell counts once);
2. modal fit of the measurement (:mod:`service.diagnosis.bode.modal_fit`): 1..3 modes by BIC,
   f and zeta per mode with confidence intervals;
3. the nominal model's Bode with only the unbalance of each disk and the runout fitted (linear
   least squares: H = c0 + u1 h1 + u2 h2), its poles at the measured first critical; the
   residuals in numbers and words;
4. speed bins split into alternating 40 rpm bands, even ones fitted, odd ones held out;
   calibration (shaft stiffness scale, modal damping) on the fit bands;
5. each linear catalog candidate (support_anisotropy with the support stiffness level and its
   principal axes at any angle to the probe, preload as a directional spring at mid-span) fitted
   on the fit bands; its held-out gain
   ``gain = 1 - E_after / E_before``, E the RMS complex residual [m] on the held-out bands,
   before = the calibrated nominal model. ``transient_passage`` (not a fault: the run-up's speed of
   passage) refits the calibrated model simulated along the measured profile, one row per
   revolution (:func:`model_bode.swept_influence`), scored on the raw rows against the steady
   calibrated model on the same rows. The nonlinear candidates (looseness, rub, oil whirl) and
   misalignment (2X) leave no mark a linear 1X Bode can score: reported as not applicable;
6. cause = the best candidate if its gain >= GAIN_MIN; else ``none`` when the calibrated model
   explains the held-out bands about as well as the data-driven modal fit (within UNEXPLAINED
   times its held-out error), ``unexplained`` if not.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize

from service.diagnosis.bode.modal_fit import bin_bode, select_modes
from service.diagnosis.bode.model_bode import (
    ModelParams,
    influence,
    model_for,
    poles,
    swept_influence,
)
from service.diagnosis.bode.sweep import sweep_grid
from service.diagnosis.bode.threads import single_blas_thread
from service.physics import load_rig

__all__ = ["GAIN_MIN", "BodeModelFit", "diagnose_bode", "fit_model", "mid_node"]

GAIN_MIN = 0.10     # relative held-out error reduction needed to name a cause
BIN_RPM = 10.0      # [rpm] averaging bin
BAND_RPM = 40.0     # [rpm] alternating fit / held-out bands
UNEXPLAINED = 1.25  # calibrated held-out error above this multiple of the modal fit's: "unexplained"
MAX_RPM = 3500.0    # [rpm] above this the RK-4 run-up's 1X is small and its phase noisy
NOT_LINEAR = {
    "looseness": "a loose support shows as 2X/3X and 1/2X, not in a linear 1X Bode",
    "rub": "a rub shows as truncated orbits and harmonics, not in a linear 1X Bode",
    "oil_whirl": "oil whirl is subsynchronous (about 0.45X): the 1X Bode does not see it",
    "misalignment": "misalignment is a 2X force: the 1X Bode does not see it",
}


@dataclass
class BodeModelFit:
    params: ModelParams
    u: np.ndarray  # complex unbalance per disk [kg m]
    c0: complex  # runout [m]
    pred: np.ndarray  # model H at every bin [m]
    fit_rms: float  # [m] on the fit bins
    held_rms: float  # [m] on the held-out bins


def mid_node(rig) -> int:
    """The node nearest the middle between the outermost supports."""
    r = load_rig(rig)
    z = r.node_z()
    zs = [z[s.node - 1] for s in r.supports]
    return int(np.argmin(np.abs(z - 0.5 * (min(zs) + max(zs))))) + 1


def _linear(h: np.ndarray, H: np.ndarray, mask: np.ndarray):
    A = np.column_stack([h, np.ones(len(H))])
    coef, *_ = np.linalg.lstsq(A[mask], H[mask], rcond=None)
    return coef, A @ coef


def _rms(r: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.abs(r) ** 2))) if r.size else float("nan")


def fit_model(rig, rpm: np.ndarray, H: np.ndarray, fit: np.ndarray, make, starts, *, probe_node: int,
              disk_nodes, max_nfev: int = 30) -> BodeModelFit:
    """Least squares over the model parameters x (``make(x) -> ModelParams``) from each start, with
    the unbalance and runout solved linearly inside; the best fit-band residual wins."""
    held = ~fit
    scale = float(np.max(np.abs(H[fit])))

    def evaluate(x):
        p = make(x)
        h = influence(model_for(rig, p), rpm, [probe_node], disk_nodes)[:, 0, :]
        coef, pred = _linear(h, H, fit)
        return p, coef, pred

    def resid(x):
        try:
            _, _, pred = evaluate(x)
        except (ValueError, np.linalg.LinAlgError):
            return np.full(2 * int(fit.sum()), 1e3)
        r = (H[fit] - pred[fit]) / scale
        return np.concatenate([r.real, r.imag])

    best = None
    for x0 in starts:
        x0 = np.asarray(x0, float)
        if x0.size:
            sol = optimize.least_squares(resid, x0, method="trf", x_scale=1.0, diff_step=1e-3, max_nfev=max_nfev)
            x = sol.x
        else:
            x = x0
        p, coef, pred = evaluate(x)
        fr = _rms(H[fit] - pred[fit])
        if best is None or fr < best.fit_rms:
            best = BodeModelFit(p, coef[:-1], complex(coef[-1]), pred, fr, _rms(H[held] - pred[held]))
    return best


def _transient_candidate(rig, rpm, H, sel, cal: BodeModelFit, band_rpm, f1_rpm, disks, probe) -> dict:
    """The run-up's speed of passage: the calibrated model simulated along the measured profile
    (one row per revolution, :func:`model_bode.swept_influence`) instead of its steady-state 1X.
    Scored on the raw rows (not the bins), against the steady calibrated model on the same rows."""
    idx = np.flatnonzero(sel)
    d = np.diff(rpm[idx])
    base = {"cause": "transient_passage", "parameters": {}, "heldout_error_before": cal.held_rms * 1e6,
            "heldout_error_after": None, "gain": 0.0, "score": 0.0, "fit_error": None}
    if idx.size < 30 or not np.all(np.diff(idx) == 1) or not (np.all(d > 0) or np.all(d < 0)):
        return dict(base, applicable=False, reason="the rows are not one monotone sweep, one row per revolution")
    r_rpm, r_H = rpm[idx], H[idx]
    fit = (np.floor(r_rpm / band_rpm).astype(int) % 2) == 0
    held = ~fit
    grid = sweep_grid(r_rpm, samples_per_rev=32)

    def cols_steady(p):
        h = influence(model_for(rig, p), r_rpm, [probe], disks)[:, 0, :]
        return np.column_stack([h[:, 0], 1j * h[:, 0], h[:, 1], 1j * h[:, 1]])

    def cols_swept(p):
        return swept_influence(model_for(rig, p), grid, probe, disks, f1_rpm)

    def solve(B):
        A = np.column_stack([B, np.ones(len(r_H)), 1j * np.ones(len(r_H))])
        Ar = np.vstack([A[fit].real, A[fit].imag])
        c, *_ = np.linalg.lstsq(Ar, np.concatenate([r_H[fit].real, r_H[fit].imag]), rcond=None)
        return A @ c

    before = _rms((r_H - solve(cols_steady(cal.params)))[held])
    scale = float(np.max(np.abs(r_H[fit])))

    def resid(x):
        e = (r_H - solve(cols_swept(ModelParams(math.exp(x[0]), math.exp(x[1])))))[fit] / scale
        return np.concatenate([e.real, e.imag])

    x0 = [math.log(cal.params.stiffness_scale), math.log(cal.params.zeta)]
    sol = optimize.least_squares(resid, x0, method="trf", diff_step=1e-3, max_nfev=12)
    p = ModelParams(math.exp(sol.x[0]), math.exp(sol.x[1]))
    pred = solve(cols_swept(p))
    after = _rms((r_H - pred)[held])
    i1 = int(np.argmin(np.abs(r_rpm - f1_rpm)))
    rate = float(np.gradient(r_rpm)[i1] * r_rpm[i1] / 60.0)  # [rpm/s]: rpm change per revolution x revolutions/s
    gain = float(1 - after / before) if before > 0 else 0.0
    return dict(base, applicable=True, parameters=dict(p.to_dict(), sweep_rate_rpm_per_s=rate),
                heldout_error_before=before * 1e6, heldout_error_after=after * 1e6, gain=gain, score=gain,
                fit_error=_rms((r_H - pred)[fit]) * 1e6, poles=poles(model_for(rig, p), f1_rpm, 3),
                scored_on="raw rows (one per revolution), alternate bands, against the steady calibrated model")


def _unb_dict(u: np.ndarray) -> list[dict]:
    return [{"disk": i + 1, "gmm": float(abs(v) * 1e6), "angle_deg": float(np.degrees(np.angle(v)))} for i, v in enumerate(u)]


def _region_rms(rpm, r, f1_rpm) -> dict:
    out = {}
    for name, lo, hi in (("below_critical", 0, 0.9 * f1_rpm), ("around_critical", 0.9 * f1_rpm, 1.15 * f1_rpm),
                         ("above_critical", 1.15 * f1_rpm, np.inf)):
        m = (rpm >= lo) & (rpm < hi)
        out[name] = {"rms_um": _rms(r[m]) * 1e6, "points": int(m.sum())}
    return out


@single_blas_thread
def diagnose_bode(rpm, H, rig="rk4", *, max_rpm: float = MAX_RPM, band_rpm: float = BAND_RPM,
                  bin_rpm: float = BIN_RPM, level: float = 0.95, max_modes: int = 3,
                  keep_curves: bool = True) -> dict:
    """Diagnose a measured 1X Bode (rpm [rpm], H [m] complex) against ``rig``; see module docstring.

    Returns the record mode's keys (residuals_nominal, calibration, candidates, cause, gain,
    explanation, info) plus ``modes`` (the identified poles), ``model_poles`` and ``bode`` (curves)."""
    rpm = np.asarray(rpm, float)
    H = np.asarray(H, complex)
    if rpm.shape != H.shape or rpm.ndim != 1:
        raise ValueError("rpm and H must be 1-D arrays of one length")
    sel = np.isfinite(rpm) & np.isfinite(H) & (rpm <= max_rpm) & (rpm > 0)
    if sel.sum() < 30:
        raise ValueError(f"only {int(sel.sum())} Bode points up to {max_rpm:.0f} rpm (need >= 30)")
    r = load_rig(rig)
    disks = [d.node for d in r.disks]
    if not disks:
        raise ValueError(f"rig {r.name}: no disks to carry an unbalance")
    probe = r.probe_node
    b_rpm, b_H, _ = bin_bode(rpm[sel], H[sel], bin_rpm)
    W = b_rpm * math.pi / 30
    best_modal, fits = select_modes(W, b_H, max_modes, level=level)
    f1 = max(best_modal.modes, key=lambda m: m.peak)  # the first critical: the highest resonance
    fit = (np.floor(b_rpm / band_rpm).astype(int) % 2) == 0
    held = ~fit
    allm = np.ones_like(fit)

    # nominal: only unbalance and runout fitted (on every bin, and on the fit bins for held-out)
    nom_p = ModelParams()
    h_nom = influence(model_for(rig, nom_p), b_rpm, [probe], disks)[:, 0, :]
    _, pred_nom_all = _linear(h_nom, b_H, allm)
    _, pred_nom_fit = _linear(h_nom, b_H, fit)
    nom_poles = poles(model_for(rig, nom_p), f1.rpm, 4)
    res_nom = b_H - pred_nom_all
    imax = int(np.argmax(np.abs(res_nom)))
    nom_f1 = min((p for p in nom_poles if p["whirl"] == "forward"), key=lambda p: p["rpm"], default=nom_poles[0])
    residuals_nominal = {
        "rms_um": _rms(res_nom) * 1e6, "measured_rms_um": _rms(b_H) * 1e6,
        "heldout_rms_um": _rms(b_H[held] - pred_nom_fit[held]) * 1e6,
        "worst_um": float(abs(res_nom[imax]) * 1e6), "worst_speed_rpm": float(b_rpm[imax]),
        "regions": _region_rms(b_rpm, res_nom, f1.rpm),
        "first_critical_rpm": {"measured": f1.rpm, "model": nom_f1["rpm"], "error_pct": 100 * (nom_f1["rpm"] / f1.rpm - 1)},
        "zeta": {"measured": f1.zeta, "model": nom_f1["zeta"]},
        "modes_below_max_rpm": {"measured": len(best_modal.modes),
                                "model": sum(1 for p in nom_poles if p["rpm"] <= max_rpm)},
    }

    # calibration on the fit bands: stiffness scale from the first critical, damping from the modal fit
    s0 = (f1.rpm / nom_f1["rpm"]) ** 2
    z0 = max(f1.zeta, 1e-3)
    kw = {"probe_node": probe, "disk_nodes": disks}
    cal = fit_model(rig, b_rpm, b_H, fit, lambda x: ModelParams(math.exp(x[0]), math.exp(x[1])),
                    [[math.log(s0), math.log(z0)]], **kw)
    node = mid_node(r)
    z_c = cal.params.zeta
    specs = {
        # principal axes at any angle to the probe (#14/#15): the angle sets how much of each split
        # mode one probe sees (and the sign of its residue), not the 90 deg between the residues of
        # the two modes one forward unbalance drives (docs/rk4.md)
        "support_anisotropy": (lambda x: ModelParams(math.exp(x[0]), math.exp(x[1])).with_ext(
            "support_anisotropy", ratio=math.exp(x[2]), k_scale=math.exp(x[3]), angle=float(x[4])),
            [(q, 0.1, a) for q in (0.25, 0.5, 2.0, 4.0) for a in np.linspace(0, math.pi / 2, 4, endpoint=False)],
            lambda g: [math.log(g[0]), math.log(g[1]), g[2]]),
        "preload": (lambda x: ModelParams(math.exp(x[0]), math.exp(x[1])).with_ext(
            "preload", k=math.exp(x[2]), angle=float(x[3]), node=node),
            [(3e3, a) for a in np.linspace(0, math.pi, 6, endpoint=False)],
            lambda g: [math.log(g[0]), g[1]]),
    }
    # the split the candidates should reproduce: the two highest measured resonances
    top2 = sorted(sorted(best_modal.modes, key=lambda m: -m.peak)[:2], key=lambda m: m.rpm)
    fa, fb = (top2[0].rpm, top2[1].rpm) if len(top2) == 2 else (f1.rpm, 1.02 * f1.rpm)
    starts_of = {}
    for cause, (make, grid, enc) in specs.items():
        # coarse stage: at each grid point the stiffness level and the split parameter (preload
        # k, support k_scale) are iterated so that the model's two lowest poles sit on fa, fb;
        # the grid point with the lowest fit-band error starts the least squares
        trial = []
        for g in grid:
            x = [math.log(cal.params.stiffness_scale), math.log(z_c)] + enc(g)
            for _ in range(6):
                lo, hi = sorted(q["rpm"] for q in poles(model_for(rig, make(x)), f1.rpm, 2))
                x[0] += 2 * math.log(fa / lo)
                ratio = (fb**2 - fa**2) / max(hi**2 - lo**2, 1e-9 * fa**2)
                x[2] += math.log(ratio) if cause == "preload" else -math.log(ratio)
                x[2] = float(np.clip(x[2], -12.0, 14.0))
            p = make(x)
            hh = influence(model_for(rig, p), b_rpm, [probe], disks)[:, 0, :]
            _, pred = _linear(hh, b_H, fit)
            trial.append((_rms(b_H[fit] - pred[fit]), x))
        trial.sort(key=lambda t: t[0])
        starts_of[cause] = [t[1] for t in trial[:1]]
    cands, fitted = [], {}
    for cause, (make, _, _) in specs.items():
        bf = fit_model(rig, b_rpm, b_H, fit, make, starts_of[cause], **kw)
        fitted[cause] = bf
        gain = float(1 - bf.held_rms / cal.held_rms) if cal.held_rms > 0 else 0.0
        d = {"cause": cause, "applicable": True, "parameters": bf.params.to_dict(),
             "heldout_error_before": cal.held_rms * 1e6, "heldout_error_after": bf.held_rms * 1e6,
             "gain": gain, "score": gain, "fit_error": bf.fit_rms * 1e6,
             "poles": poles(model_for(rig, bf.params), f1.rpm, 3)}
        cands.append(d)
    cands.append(_transient_candidate(rig, rpm, H, sel, cal, band_rpm, f1.rpm, disks, probe))
    for cause, why in NOT_LINEAR.items():
        cands.append({"cause": cause, "applicable": False, "reason": why, "parameters": {},
                      "heldout_error_before": cal.held_rms * 1e6, "heldout_error_after": None,
                      "gain": 0.0, "score": 0.0, "fit_error": None})
    ranked = sorted((c for c in cands if c["applicable"]), key=lambda c: -c["gain"])
    top = ranked[0] if ranked else None
    modal_held = _rms(b_H[held] - best_modal.predict(W)[held])
    if top is not None and top["gain"] >= GAIN_MIN:
        cause, gain, ext = top["cause"], top["gain"], fitted.get(top["cause"])
    else:
        cause = "none" if cal.held_rms <= UNEXPLAINED * modal_held else "unexplained"
        gain, ext = (max(0.0, top["gain"]) if top else 0.0), None

    calib_gain = float(1 - cal.held_rms / _rms(b_H[held] - pred_nom_fit[held]))
    cal_poles = poles(model_for(rig, cal.params), f1.rpm, 3)
    calibration = {"stiffness_scale": cal.params.stiffness_scale, "zeta": cal.params.zeta,
                   "unbalance": _unb_dict(cal.u), "runout_um": {"re": cal.c0.real * 1e6, "im": cal.c0.imag * 1e6},
                   "fit_error": cal.fit_rms * 1e6, "heldout_error": cal.held_rms * 1e6,
                   "nominal_heldout_error": residuals_nominal["heldout_rms_um"],
                   "modal_fit_heldout_error": modal_held * 1e6, "gain_vs_nominal": calib_gain,
                   "units": "um RMS complex residual"}
    out = {
        "mode": "bode",
        "modes": dict(best_modal.to_dict(), fits=[{"n_modes": len(f.modes), "bic": f.bic, "rms_um": f.rms * 1e6,
                                                   "modes": [m.to_dict() for m in f.modes]} for f in fits]),
        "model_poles": {"nominal": nom_poles, "calibrated": cal_poles,
                        "extended": poles(model_for(rig, ext.params), f1.rpm, 3) if ext else None},
        "residuals_nominal": residuals_nominal, "calibration": calibration, "candidates": cands,
        "cause": cause, "gain": float(gain),
        "info": {"rig": r.name, "probe_node": probe, "probe_direction": "x", "bins": int(b_rpm.size),
                 "bin_rpm": bin_rpm, "band_rpm": band_rpm, "max_rpm": max_rpm, "level": level,
                 "split": f"alternate {band_rpm:.0f} rpm speed bands: even fitted, odd held out",
                 "gain_min": GAIN_MIN, "points_used": int(sel.sum())},
    }
    if ext is None and cause not in ("none", "unexplained"):
        out["model_poles"]["extended"] = next(c for c in cands if c["cause"] == cause)["poles"]
    out["explanation"] = _explain(out, ext)
    if keep_curves:
        def c(a):
            return {"re": (a.real * 1e6).tolist(), "im": (a.imag * 1e6).tolist()}
        out["bode"] = {"rpm": b_rpm.tolist(), "fit_band": fit.tolist(), "units": "um", "measured": c(b_H),
                       "nominal": c(pred_nom_all), "calibrated": c(cal.pred),
                       "extended": c(ext.pred) if ext else None, "modal_fit": c(best_modal.predict(W)),
                       "candidates": {k: c(v.pred) for k, v in fitted.items()}}
    return out


def _explain(d: dict, ext) -> str:
    rn, cal, m = d["residuals_nominal"], d["calibration"], d["modes"]["modes"]
    fc = rn["first_critical_rpm"]
    lines = [
        "Measured poles: " + ", ".join(f"{x['rpm']:.0f} rpm (zeta {x['zeta']:.3f}, {100 * d['info']['level']:.0f} % "
                                      f"{x['rpm_ci'][0]:.0f}-{x['rpm_ci'][1]:.0f} rpm)" for x in m) + ".",
        (f"Nominal model: first critical {fc['model']:.0f} rpm vs measured {fc['measured']:.0f} rpm "
         f"({fc['error_pct']:+.1f} %), damping {rn['zeta']['model']:.5f} vs {rn['zeta']['measured']:.3f}, "
         f"{rn['modes_below_max_rpm']['model']} model pole(s) vs {rn['modes_below_max_rpm']['measured']} measured below "
         f"{d['info']['max_rpm']:.0f} rpm; residual {rn['rms_um']:.2f} um RMS of {rn['measured_rms_um']:.2f} um, worst "
         f"{rn['worst_um']:.1f} um at {rn['worst_speed_rpm']:.0f} rpm."),
        (f"Calibrated (shaft stiffness x{cal['stiffness_scale']:.3f}, modal damping {cal['zeta']:.4f}): held-out error "
         f"{cal['heldout_error']:.2f} um (nominal {cal['nominal_heldout_error']:.2f} um, "
         f"held-out gain {cal['gain_vs_nominal']:.2f}; "
         f"modal fit {cal['modal_fit_heldout_error']:.2f} um)."),
        "Held-out gains: " + ", ".join(f"{c['cause']} {c['gain']:+.2f}" for c in d["candidates"] if c["applicable"])
        + "; not applicable to a 1X Bode: " + ", ".join(c["cause"] for c in d["candidates"] if not c["applicable"]) + ".",
    ]
    named = next((c for c in d["candidates"] if c["cause"] == d["cause"]), None)
    if named is not None:
        ps = ", ".join(f"{k} = {v:.4g}" for k, v in (named["parameters"].get("parameters") or named["parameters"]).items()
                       if isinstance(v, (int, float)) and v is not None)
        lines.append(f"Cause {d['cause']}: fitted {ps}; held-out error {named['heldout_error_before']:.2f} -> "
                     f"{named['heldout_error_after']:.2f} um (gain {d['gain']:.2f}).")
    else:
        lines.append(f"No extension reduces the held-out error by {GAIN_MIN:.0%}: cause {d['cause']}"
                     + (f" (the calibrated model's held-out error is {cal['heldout_error'] / cal['modal_fit_heldout_error']:.2f}"
                        " times the modal fit's: structure the model does not reproduce)."
                        if d["cause"] == "unexplained" else "."))
    return " ".join(lines)
