"""Diagnosis from measured poles only (e.g. the seed's ``seed_poles.csv``): one frequency per direction.

The FE rotor of the rig (``service.physics``) gives the first two modes at standstill; each is
called horizontal or vertical by where its probe-node motion lies (|X|^2 > |Y|^2: horizontal).
A stiffness scale s multiplies K (M unchanged), so every frequency scales by sqrt(s) exactly.

Without a reference condition (the healthy state itself vs the nominal model):
  calibrated isotropic model:  sqrt(s) = sum f_meas f_nom / sum f_nom^2 (least squares), residual e0;
  candidates with the scale refitted: support_anisotropy (kxx/kyy ratio, ``physics`` fault),
  looseness (the loose mounts' stiffness factor, both axes), preload (static force + frame
  stiffness in y, ``physics`` fault). Two numbers, two parameters: the gain is in-sample and
  significance is judged against the stated frequency uncertainty f_sd: the cause is named when the
  calibrated isotropic model misses by more than 3 f_sd (rms) and the candidate removes >= 50 % of
  it. Default f_sd = 0.1 Hz: the precision of an AR frequency from the seed's 80 s of a 44 Hz,
  zeta 0.05 mode, sd(f)/f ~ zeta / sqrt(pi zeta n_cycles) = 0.2 % (design notes, section 2).

With a reference condition (e.g. looseness vs reference): scale and anisotropy are calibrated on
the reference exactly and frozen; each candidate then has one parameter, fitted on one direction
and scored on the other (leave-one-direction-out), which is a true held-out error.
"""
from __future__ import annotations

import csv
from dataclasses import replace
from functools import lru_cache
from pathlib import Path

import numpy as np

__all__ = ["read_poles_csv", "fe_direction_freqs", "diagnose_poles"]


def read_poles_csv(path: str | Path) -> list[dict]:
    """Rows of a poles CSV with at least columns condition, direction, f_hz (setup optional)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such file")
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    need = {"condition", "direction", "f_hz"}
    if not rows or not need <= set(rows[0]):
        raise ValueError(f"{path}: needs columns {sorted(need)}, has {sorted(rows[0]) if rows else 'none'}")
    for r in rows:
        try:
            r["f_hz"] = float(r["f_hz"])
        except ValueError:
            raise ValueError(f"{path}: f_hz {r['f_hz']!r} is not a number") from None
        r["direction"] = r["direction"].strip().lower()
    return rows


def _pair(rows: list[dict], condition: str, setup: str | None) -> tuple[float, float]:
    sel = [r for r in rows if r["condition"] == condition and (setup is None or r.get("setup", setup) == setup)]
    d = {r["direction"]: r["f_hz"] for r in sel}
    h = d.get("horizontal", d.get("x"))
    v = d.get("vertical", d.get("y"))
    if h is None or v is None:
        raise ValueError(f"poles file: condition {condition!r} (setup {setup}) needs a horizontal and a vertical row")
    return float(h), float(v)


def fe_direction_freqs(rig, faults=(), *, stiffness_scale: float = 1.0, loose_factor: float = 1.0,
                       loose_node: int = 0) -> tuple[float, float]:
    """(f_h, f_v) [Hz] of the first two modes of the FE rig at standstill (cached per arguments).

    loose_factor multiplies the linear stiffness of the support at ``loose_node`` (0: every
    support) in both axes: the looseness fault at small amplitude, where the loose joint's soft
    branch carries the load. ASSUMPTION: the seed loosened the bearing mounting, so by default all
    supports lose stiffness together.
    """
    from service.physics.faults import as_faults

    return _fe_cached(str(rig), as_faults(faults), float(stiffness_scale), float(loose_factor), int(loose_node))


@lru_cache(maxsize=512)
def _fe_cached(rig: str, faults: tuple, stiffness_scale: float, loose_factor: float,
               loose_node: int) -> tuple[float, float]:
    from service.physics.beam import X, Y, dof
    from service.physics.modal import eigen
    from service.physics.model import build_model, linearised_matrices
    from service.physics.rig import load_rig

    rig = load_rig(rig)
    if loose_factor != 1.0:
        sups = tuple(replace(s, kxx=s.kxx * loose_factor, kyy=s.kyy * loose_factor) if loose_node in (0, s.node) else s
                     for s in rig.supports)
        rig = rig.with_(supports=sups)
    model = build_model(rig, faults)
    M, C, K = linearised_matrices(model, 0.0)
    s, V = eigen(M, C, K * stiffness_scale, n_modes=2)
    f = s.imag / (2 * np.pi)
    p = model.probe_node if hasattr(model, "probe_node") else rig.probe_node
    ix, iy = dof(p, X), dof(p, Y)
    xs = np.abs(V[ix]) ** 2 - np.abs(V[iy]) ** 2
    if np.isclose(f[0], f[1], rtol=1e-7):  # degenerate pair (isotropic): no preferred direction
        fm = float(np.mean(f))
        return fm, fm
    h = int(np.argmax(xs))
    return float(f[h]), float(f[1 - h])


def _fit_scale(meas, model) -> float:
    m, n = np.asarray(meas), np.asarray(model)
    return float((m @ n / (n @ n)) ** 2)


def _rms(a) -> float:
    return float(np.sqrt(np.mean(np.square(a))))


def _ratio_grid(rig, base_faults=(), values=None):
    from service.physics.faults import SupportAnisotropy

    values = np.linspace(0.5, 2.0, 13) if values is None else values
    out = []
    for r in values:
        fh, fv = fe_direction_freqs(rig, tuple(base_faults) + (SupportAnisotropy(ratio=float(r)),))
        out.append((float(r), fh, fv))
    return out


def _solve_anisotropy(rig, fh, fv):
    """(ratio, scale) reproducing (fh, fv) exactly: interpolate the FE split, then the scale."""
    g = _ratio_grid(rig)
    r = np.array([x[0] for x in g])
    q = np.array([x[1] / x[2] for x in g])
    o = np.argsort(q)
    ratio = float(np.interp(fh / fv, q[o], r[o]))
    from service.physics.faults import SupportAnisotropy

    f1 = fe_direction_freqs(rig, (SupportAnisotropy(ratio=ratio),))
    return ratio, _fit_scale([fh, fv], f1), f1


def _invert(grid: np.ndarray, pred: np.ndarray, target: float) -> float:
    """Parameter value whose prediction equals ``target`` (linear interpolation; the nearest end
    of the grid when the target is out of reach)."""
    d = pred - target
    cross = np.flatnonzero(np.sign(d[:-1]) * np.sign(d[1:]) <= 0)
    if cross.size == 0:
        return float(grid[int(np.argmin(np.abs(d)))])
    i = int(cross[0])
    if d[i] == d[i + 1]:
        return float(grid[i])
    return float(grid[i] + (grid[i + 1] - grid[i]) * d[i] / (d[i] - d[i + 1]))


SD_SWEEP_HZ = (0.1, 0.15, 0.2, 0.25)  # the range of AR frequency uncertainty the seed's 80 s records allow


def diagnose_poles(path, rig="seed-a", *, condition: str = "reference", reference: str | None = None,
                   setup: str | None = None, f_sd: float = 0.1, sweep: tuple[float, ...] = SD_SWEEP_HZ) -> dict:
    """Diagnose a measured pole pair against the FE rig (see module docstring); the JSON contract.

    The verdict is taken at ``f_sd`` and again at every assumed uncertainty of ``sweep`` [Hz]: a
    pole table carries no uncertainty of its own, so a verdict that flips inside that range is not
    one the data can make. ``info["sd_sweep"]`` lists the cause at each value, ``info["decided"]``
    says whether they agree, and the explanation says so when they do not (the cause stays the one
    at ``f_sd``).
    """
    result = _diagnose_at(path, rig, condition=condition, reference=reference, setup=setup, f_sd=f_sd)
    sds = sorted({float(v) for v in sweep} | {float(f_sd)})
    verdicts = [(v, result["cause"] if v == f_sd else
                 _diagnose_at(path, rig, condition=condition, reference=reference, setup=setup, f_sd=v)["cause"])
                for v in sds]
    causes = {c for _, c in verdicts}
    result["info"]["sd_sweep"] = [{"f_sd_hz": v, "cause": c} for v, c in verdicts]
    result["info"]["decided"] = len(causes) == 1
    span = f"{sds[0]:.2f}-{sds[-1]:.2f} Hz"
    if len(causes) == 1:
        result["explanation"] += f" The verdict holds for an assumed frequency uncertainty of {span}."
    else:
        each = ", ".join(f"{c} at {v:.2f} Hz" for v, c in verdicts)
        result["explanation"] += (f" The data cannot decide: over an assumed frequency uncertainty of {span} the "
                                  f"verdict changes ({each}); a pole table states no uncertainty of its own.")
    return result


def _diagnose_at(path, rig, *, condition: str, reference: str | None, setup: str | None, f_sd: float) -> dict:
    """The verdict at one assumed frequency uncertainty ``f_sd`` [Hz]."""
    from service.physics.faults import Preload, SupportAnisotropy

    rows = read_poles_csv(path)
    if setup is None:
        name = str(rig)
        setup = "B" if name.endswith("seed-b") else "A"
        if not any(r.get("setup", setup) == setup for r in rows):
            setup = None
    fh, fv = _pair(rows, condition, setup)
    meas = np.array([fh, fv])
    nom = np.array(fe_direction_freqs(rig))
    res_nom = {"measured_hz": {"horizontal": fh, "vertical": fv},
               "nominal_hz": {"horizontal": nom[0], "vertical": nom[1]},
               "offset_hz": {"horizontal": fh - nom[0], "vertical": fv - nom[1]},
               "split_measured_hz": fh - fv, "split_nominal_hz": nom[0] - nom[1],
               "error_rms_hz": _rms(meas - nom)}
    cands = []
    if reference is None:
        s = _fit_scale(meas, nom)
        cal_f = np.sqrt(s) * nom
        e0 = _rms(meas - cal_f)
        calib = {"stiffness_scale": s, "f_hz": {"horizontal": cal_f[0], "vertical": cal_f[1]}, "error_rms_hz": e0,
                 "note": "isotropic model, stiffness scale by least squares on both directions"}
        ratio, s_a, f1 = _solve_anisotropy(rig, fh, fv)
        fa = np.sqrt(s_a) * np.array(f1)
        cands.append(("support_anisotropy", {"stiffness_ratio_kxx_kyy": ratio, "stiffness_scale": s_a}, fa))
        best_l = None
        for lf in np.linspace(0.2, 1.0, 9):
            f1 = np.array(fe_direction_freqs(rig, loose_factor=float(lf)))
            sl = _fit_scale(meas, f1)
            e = _rms(meas - np.sqrt(sl) * f1)
            if best_l is None or e < best_l[0]:
                best_l = (e, float(lf), sl, np.sqrt(sl) * f1)
        cands.append(("looseness", {"loose_stiffness_factor": best_l[1], "stiffness_scale": best_l[2]}, best_l[3]))
        best_p = None
        for F in np.linspace(0.0, 100.0, 6):
            f1 = np.array(fe_direction_freqs(rig, (Preload(force=float(F)),)))
            sp = _fit_scale(meas, f1)
            e = _rms(meas - np.sqrt(sp) * f1)
            if best_p is None or e < best_p[0]:
                best_p = (e, float(F), sp, np.sqrt(sp) * f1)
        cands.append(("preload", {"force_n": best_p[1], "stiffness_scale": best_p[2]}, best_p[3]))
        out_c = []
        for name, params, f in cands:
            e1 = _rms(meas - f)
            gain = 1 - e1 / e0 if e0 > 0 else 0.0
            out_c.append({"cause": name, "parameters": params, "heldout_error_before": e0, "heldout_error_after": e1,
                          "gain": gain, "score": gain * e0 / f_sd, "predicted_hz": {"horizontal": f[0], "vertical": f[1]},
                          "scoring": "in-sample (2 observations); significance against f_sd"})
        best = max(out_c, key=lambda c: c["gain"])
        significant = e0 / f_sd > 3.0 and best["gain"] >= 0.5
        scoring = (f"two frequencies, no held-out split possible: the calibrated isotropic model misses by "
                   f"{e0:.2f} Hz rms ({e0 / f_sd:.1f} sd of {f_sd} Hz)")
    else:
        rh, rv = _pair(rows, reference, setup)
        ratio, s_ref, f1 = _solve_anisotropy(rig, rh, rv)
        base_faults = (SupportAnisotropy(ratio=ratio),)
        ref_f = np.sqrt(s_ref) * np.array(f1)
        e0 = _rms(meas - ref_f)
        calib = {"reference_condition": reference, "stiffness_scale": s_ref, "stiffness_ratio_kxx_kyy": ratio,
                 "f_hz": {"horizontal": ref_f[0], "vertical": ref_f[1]}, "error_rms_hz": e0,
                 "note": "scale and anisotropy calibrated exactly on the reference condition, then frozen"}

        def family(name):
            if name == "looseness":
                grid = np.linspace(0.1, 1.5, 15)
                # the loose mount's soft branch carries the load: the mount's own anisotropy
                # (calibrated on the reference) is lost with it (ASSUMPTION, see docs/diagnosis.md)

                def loose(v):
                    return np.sqrt(s_ref) * np.array(fe_direction_freqs(rig, (), loose_factor=float(v)))

                return grid, loose, "loose_stiffness_factor"
            if name == "support_anisotropy":
                grid = ratio * np.linspace(0.6, 1.6, 11)

                def anisotropic(v):
                    return np.sqrt(s_ref) * np.array(fe_direction_freqs(rig, (SupportAnisotropy(ratio=float(v)),)))

                return grid, anisotropic, "stiffness_ratio_kxx_kyy"
            grid = np.linspace(-100.0, 100.0, 11)

            def preloaded(v):
                return np.sqrt(s_ref) * np.array(fe_direction_freqs(rig, base_faults + (Preload(force=float(v)),)))

            return grid, preloaded, "force_n"

        out_c = []
        for name in ("support_anisotropy", "looseness", "preload"):
            grid, fn, pname = family(name)
            preds = np.array([fn(v) for v in grid])              # (G, 2)
            held = []
            fitted = {}
            for d in (0, 1):                                     # fit on direction d, score the other
                v = _invert(grid, preds[:, d], meas[d])
                fitted["horizontal" if d == 0 else "vertical"] = v
                held.append(float(np.interp(v, grid, preds[:, 1 - d])) - meas[1 - d])
            jall = int(np.argmin(np.sum((preds - meas) ** 2, axis=1)))
            e1 = _rms(held)
            gain = 1 - e1 / e0 if e0 > 0 else 0.0
            out_c.append({"cause": name, "parameters": {pname: float(grid[jall]), "fitted_per_direction": fitted},
                          "heldout_error_before": e0, "heldout_error_after": e1, "gain": gain,
                          "score": gain * e0 / f_sd,
                          "predicted_hz": {"horizontal": float(preds[jall, 0]), "vertical": float(preds[jall, 1])},
                          "scoring": "leave one direction out: fitted on one, scored on the other"})
        best = max(out_c, key=lambda c: c["gain"])
        significant = e0 / f_sd > 3.0 and best["gain"] >= 0.5 and best["heldout_error_after"] < e0 - 3 * f_sd
        scoring = f"reference {reference!r}: the frozen model misses {condition!r} by {e0:.2f} Hz rms"
    cause = best["cause"] if significant else "none"
    gain = best["gain"] if significant else max(0.0, best["gain"])
    ranked = ", ".join(f"{c['cause']} {c['gain']:+.2f}" for c in sorted(out_c, key=lambda c: -c["gain"]))
    expl = (f"Measured {condition}: {fh:.1f} Hz horizontal, {fv:.1f} Hz vertical (split {fh - fv:+.1f} Hz). "
            f"Nominal {Path(str(rig)).stem} model: {nom[0]:.1f} / {nom[1]:.1f} Hz (split {nom[0] - nom[1]:+.2f} Hz)"
            + (": an isotropic rotor gives one frequency for both directions and cannot produce the split. "
               if reference is None else ". ") + f"{scoring}. "
            f"Gains: {ranked}. ")
    if cause != "none":
        ps = ", ".join(f"{k} = {v:.4g}" for k, v in best["parameters"].items() if isinstance(v, float))
        expl += (f"Cause {cause} ({ps}): error {best['heldout_error_before']:.2f} -> "
                 f"{best['heldout_error_after']:.2f} Hz, gain {best['gain']:.2f}.")
    else:
        expl += "No candidate is significant: cause none."
    return {"residuals_nominal": res_nom, "calibration": calib, "candidates": out_c, "cause": cause,
            "gain": float(gain), "explanation": expl,
            "info": {"mode": "poles", "condition": condition, "reference": reference, "setup": setup, "f_sd_hz": f_sd}}
