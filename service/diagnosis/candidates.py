"""Candidate extensions of the calibrated model, each fitted on the fit bands, scored on the others.

Catalog (parameters of :class:`service.diagnosis.reduced.Reduced`, searched on a grid scaled to
the record: A is the orbit scale [m] (:func:`orbit_scale`) of the calibrated fault-free model
along the measured speed profile (the measured orbit would be inflated or clipped by the very fault
a candidate stands for), W_max the top running speed [rad/s]):

support_anisotropy  a in {0.7, 1, 1.35} a0, a0 = (fx^2 - fy^2) / (fx^2 + fy^2) from the pole split
looseness           s in {1, 1.5, 2.5} s0, s0 = 1 - fy^2 / fx^2 (clipped 0.1-0.6); gap g / A in {0.02, 0.15, 0.35}
preload             p in {0.8, 1.2} p0, p0 = fy^2 / fx^2 - 1 (clipped 0.02-0.3); l_nl / A in {2.5, 3.5, 5, 7}
rub                 delta / A in {0.35, 0.5, 0.65, 0.85, 1.05}, kappa in {1.5, 4} (the contact itself
                    lowers the calibrated unbalance, so A is an underestimate)
oil_whirl           W_th / W_max in {0.5, 0.6, 0.7, 0.8, 0.9, 1.05}; orbit limit r_lim from the
                    residual orbit at top speed r_top = r_lim sqrt(W_max / W_th - 1)
misalignment        complex 2X force a2: linear least squares on the 2X features (unit-force run)

For each grid point the stiffness scale and the unbalance are re-fitted on the fit bands (the
candidate may shift the frequencies; for oil whirl the stiffness comes from the fit bands below
the candidate's onset, since above it the whirl replaces the free-mode pole), then the fit-band
error picks the parameters; the parameters of the winner can then be refined by one coordinate
sweep of x0.8 / x1.25 steps (``refine=True``; always for rub, whose clearance and contact
stiffness trade off against each other: on the 140 s tuning cases rub 15 -> 18 of 20). For the
three candidates that split the x and y poles (anisotropy, looseness, preload) one secant step on
the split parameter first makes the candidate's median split match the measured one (kept when
the fit error drops). The held-out error of the winner is compared with the calibrated nominal
model's on the held-out bands:
    gain = 1 - E_after / E_before.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from service.diagnosis.calibrate import Calibration, refit
from service.diagnosis.features import Features
from service.diagnosis.model import Run, order_weight
from service.diagnosis.score import error, realisation_scales, residuals

__all__ = ["CAUSES", "Candidate", "fit_candidates"]

CAUSES = ("support_anisotropy", "looseness", "preload", "rub", "oil_whirl", "misalignment")


@dataclass
class Candidate:
    cause: str
    parameters: dict
    fit_error: float
    heldout_error_before: float
    heldout_error_after: float
    features: Features | None = field(default=None, repr=False)

    @property
    def gain(self) -> float:
        b, a = self.heldout_error_before, self.heldout_error_after
        return float(1 - a / b) if b > 0 and np.isfinite(a) else 0.0

    def to_dict(self) -> dict:
        return {"cause": self.cause, "parameters": self.parameters,
                "heldout_error_before": self.heldout_error_before,
                "heldout_error_after": self.heldout_error_after,
                "gain": self.gain, "score": self.score, "fit_error": self.fit_error}

    score: float = 0.0


def orbit_scale(x: np.ndarray, y: np.ndarray) -> float:
    """A [m]: 99th percentile of |x - median x| and |y - median y| (how far the journal moves)."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    return float(np.percentile(np.abs(np.concatenate([x - np.median(x), y - np.median(y)])), 99))


def _grids(cause: str, cal: Calibration, meas: Features, fit: np.ndarray, A: float) -> list[dict]:
    Ay = A
    wmax = float(np.max(meas.omega))
    fx, fy = np.nanmedian(meas.f[0, fit]), np.nanmedian(meas.f[1, fit])
    if cause == "support_anisotropy":
        a0 = float((fx**2 - fy**2) / (fx**2 + fy**2)) if np.isfinite(fx) and np.isfinite(fy) else 0.0
        if abs(a0) < 0.005:
            a0 = 0.01
        return [{"aniso": a0 * s} for s in (0.7, 1.0, 1.35)]
    if cause == "looseness":
        # softening in y: the open joint's share of a cycle makes the apparent loss <= s
        s0 = float(np.clip(1 - fy**2 / fx**2, 0.1, 0.6)) if np.isfinite(fx) and np.isfinite(fy) else 0.3
        # a wider gap opens less often, so the same apparent split needs a larger loss
        return [{"loose_s": min(0.9, s0 * k), "loose_gap": g * Ay} for k in (1.0, 1.5, 2.5) for g in (0.02, 0.15, 0.35)]
    if cause == "preload":
        p0 = float(np.clip(fy**2 / fx**2 - 1, 0.02, 0.3)) if np.isfinite(fx) and np.isfinite(fy) else 0.08
        return [{"preload_p": p0 * k, "l_nl": ln * A} for k in (0.8, 1.2) for ln in (2.5, 3.5, 5.0, 7.0)]
    if cause == "rub":
        return [{"rub_delta": d * Ay, "rub_kappa": k} for d in (0.35, 0.5, 0.65, 0.85, 1.05) for k in (1.5, 4.0)]
    if cause == "oil_whirl":
        # the limit cycle r = r_lim sqrt(W / W_th - 1): r_lim from the residual orbit at top speed
        top = meas.omega >= np.percentile(meas.omega, 90)
        r_top = float(np.sqrt(2) * np.nanmedian(meas.rms[:, top]))
        out = []
        for r in (0.5, 0.6, 0.7, 0.8, 0.9, 1.05):
            rl = r_top / np.sqrt(1 / r - 1) if r < 0.98 else 4 * A
            out.append({"whirl_onset": r * wmax, "whirl_rlim": float(np.clip(rl, 0.5 * A, 20 * A))})
        return out
    raise ValueError(f"unknown cause {cause!r}")


def _public(cause: str, p: dict, cal: Calibration) -> dict:
    """Parameters in the units the report states."""
    if cause == "support_anisotropy":
        a = p["aniso"]
        return {"stiffness_ratio_kx_ky": (1 + a) / (1 - a), "a": a}
    if cause == "looseness":
        return {"stiffness_loss": p["loose_s"], "gap_um": p["loose_gap"] * 1e6}
    if cause == "preload":
        pp = p["preload_p"]
        return {"vertical_stiffening": pp, "static_offset_um": p["l_nl"] * np.sqrt(pp / 3) * 1e6}
    if cause == "rub":
        return {"clearance_um": p["rub_delta"] * 1e6, "contact_stiffness_ratio": p["rub_kappa"]}
    if cause == "oil_whirl":
        return {"onset_rpm": p["whirl_onset"] * 60 / (2 * np.pi)}
    if cause == "misalignment":
        m = complex(p["mis"])
        return {"force_2x_per_kg": abs(m), "phase_deg": float(np.degrees(np.angle(m)))}
    return dict(p)


def _score_point(run, meas, cal, params, fit, held, stiffness=True):
    m = cal.model.with_(**params)
    sm = None
    if "whirl_onset" in params:
        # above its onset the whirl replaces the free-mode pole: the stiffness comes from below it
        sm = fit & (meas.omega < 0.95 * params["whirl_onset"])
        stiffness = stiffness and int(sm.sum()) >= 3
    m, lin, feat = refit(run, meas, m, fit, stiffness=stiffness, iterations=1, tol_f=0.01, tol_alpha=0.15,
                         stiffness_mask=sm)
    res = residuals(meas, feat)
    return m, feat, error(res, fit), error(res, held)


def _misalignment(run: Run, meas: Features, cal: Calibration, fit, held):
    base = run.features(cal.model)
    unit = run.features(cal.model.with_(mis=1.0 + 0j))
    dH = unit.H[:, 1] - base.H[:, 1]            # response to a unit 2X force (linear model)
    rows, rhs = [], []
    w = order_weight(meas, 1)
    for d in range(2):
        ok = fit & np.isfinite(meas.H[d, 1]) & np.isfinite(dH[d])
        for b in np.flatnonzero(ok):
            r = np.zeros(3, complex)
            r[0] = dH[d, b]
            r[1 + d] = 1.0
            rows.append(w[d, b] * r)
            rhs.append(w[d, b] * (meas.H[d, 1, b] - base.H[d, 1, b]))
    if not rows:
        return None
    sol, *_ = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)
    params = {"mis": complex(sol[0])}
    return params


# parameters refined after the grid (multiplicative steps, fit bands only)
FREE = {"support_anisotropy": ("aniso",), "looseness": ("loose_s", "loose_gap"),
        "preload": ("preload_p", "l_nl"), "rub": ("rub_delta", "rub_kappa"),
        "oil_whirl": ("whirl_onset", "whirl_rlim")}
STEPS = (0.8, 1.25)
ALWAYS_REFINE = ("rub",)  # contact clearance and stiffness trade off: the 2-D grid alone is too coarse


# candidates that explain the x/y pole split, with the parameter that sets it and the split it
# gives as a function of q = median (f_y / f_x)^2 on the fit bands
SPLIT = {"support_anisotropy": ("aniso", lambda q: (1 - q) / (1 + q)),
         "looseness": ("loose_s", lambda q: 1 - q),
         "preload": ("preload_p", lambda q: q - 1)}


def _split_q(feat: Features, fit: np.ndarray) -> float:
    with np.errstate(invalid="ignore", divide="ignore"):
        q = (feat.f[1, fit] / feat.f[0, fit]) ** 2
    q = q[np.isfinite(q)]
    return float(np.median(q)) if q.size >= 3 else float("nan")


def _match_split(run, meas, cal, cause, best, fit, held):
    """One secant step on the split parameter so that the candidate's median pole split matches the
    measured one (the grid is coarse, and the split is what these three candidates are about; a
    better split fit must not be lost to a coarse grid). Kept only when the fit-band error drops."""
    key, eff = SPLIT[cause]
    params, feat = best[0], best[1]
    e_meas, e_mod = eff(_split_q(meas, fit)), eff(_split_q(feat, fit))
    if not (np.isfinite(e_meas) and np.isfinite(e_mod)) or abs(e_mod) < 1e-4 or e_meas * e_mod <= 0:
        return best
    p2 = dict(params)
    p2[key] = params[key] * float(np.clip(e_meas / e_mod, 0.5, 2.0))
    m, f2, e_fit, e_held = _score_point(run, meas, cal, p2, fit, held)
    return (p2, f2, e_fit, e_held, m) if e_fit < best[2] else best


def fit_candidates(run: Run, meas: Features, cal: Calibration, fit: np.ndarray, held: np.ndarray,
                   causes=CAUSES, A: float | None = None, refine: bool = False) -> list[Candidate]:
    """Fit every candidate on ``fit`` bands and score it on ``held`` bands (see module docstring)."""
    out = []
    for cause in causes:
        if cause == "misalignment":
            p = _misalignment(run, meas, cal, fit, held)
            grid = [] if p is None else [p]
            stiff = False
        else:
            grid = _grids(cause, cal, meas, fit, A if A else 1e-5)
            stiff = True
        best = None
        for params in grid:
            m, feat, e_fit, e_held = _score_point(run, meas, cal, params, fit, held, stiffness=stiff)
            if best is None or e_fit < best[2]:
                best = (params, feat, e_fit, e_held, m)
        if best is None:
            continue
        if cause in SPLIT:
            best = _match_split(run, meas, cal, cause, best, fit, held)
        if (refine or cause in ALWAYS_REFINE) and cause in FREE:
            # one coordinate sweep around the best grid point (fit bands only): the grid is coarse
            for key in FREE[cause]:
                if not best[0].get(key):
                    continue
                for k in STEPS:
                    p2 = dict(best[0])
                    p2[key] = best[0][key] * k
                    if key == "whirl_onset" and p2[key] > 1.1 * float(np.max(meas.omega)):
                        continue
                    m, feat, e_fit, e_held = _score_point(run, meas, cal, p2, fit, held, stiffness=stiff)
                    if e_fit < best[2]:
                        best = (p2, feat, e_fit, e_held, m)
                        break
        params, feat, e_fit, e_held, m = best
        # the held-out comparison uses a yardstick that also holds the candidate's own noise
        # spread band by band: a self-excited or intermittent-contact model scatters where the
        # calibrated linear one does not, and its bands would otherwise count as misses of both
        own = realisation_scales(run.features(m, seed=run.seed + 1), feat, per_band=True)
        e_before = error(residuals(meas, cal.features, own), held)
        e_after = error(residuals(meas, feat, own), held)
        c = Candidate(cause, _public(cause, params, cal), e_fit, e_before, e_after, feat)
        c.score = c.gain
        out.append(c)
    return out
