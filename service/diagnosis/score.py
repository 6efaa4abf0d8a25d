"""Residuals between measured and model features, the error they add up to, the held-out split.

Each feature family j gives normalised residuals r = (measured - model) / s per band and direction,
with s combining both estimates' standard deviations and a model-error floor:

    H_k (k = 1..3):  r = |H_meas - H_mod| / sqrt(sd_meas^2 + sd_mod^2 + (0.05 |H_meas|)^2 + h0^2)
    f:               r = (f_meas - f_mod) / sqrt(f_sd_meas^2 + f_sd_mod^2 + 0.25^2)       [Hz]
    zeta:            r = (zeta_meas - zeta_mod) / sqrt(zeta_sd_meas^2 + zeta_sd_mod^2 + 0.003^2)
    noise:           r = ln(rms_meas / rms_mod) / 0.15                                    (residual rms)
    dc:              r = (dc_meas - dc_mod) / sqrt(sd_meas^2 + sd_mod^2 + (0.05 |dc_meas|)^2 + h0^2)
                     (centreline shift vs speed)
    nl:              r = mean over k = 2, 3 of (nl_k,meas - nl_k,mod) / 0.2   (free-mode harmonics, decades)

The error of a band set is the mean over families of the mean robust loss
rho(r) = c^2 ln(1 + r^2 / c^2), c = 3 (Cauchy: a wild band cannot dominate). For a perfect model
with calibrated standard deviations the error is about 0.8; a model that misses an effect by
many standard deviations scores tens.

The analytic sd of the noise-driven features (residual rms, free-mode harmonics, pole frequency
and damping) is too small for a lightly damped rotor: a 2 s band holds only a few decay times of
the noise-driven free vibration, so two runs of the same machine differ by far more than the
formulas say, and every model would look wrong by several sd. :func:`realisation_scales` measures
that spread from two simulations of one model that differ only in their noise seed (robust sd of
the band-by-band differences, per family and direction); :func:`residuals` then divides by the
larger of the analytic sd and this spread. The difference of two realisations has the variance of
measured minus model, so no factor sqrt(2) is needed.

Held-out scoring: the bands are split by alternation (even bands fit, odd bands score), so both
halves span the whole speed range.
"""
from __future__ import annotations

import warnings

import numpy as np

from service.diagnosis.features import Features

__all__ = ["FAMILIES", "residuals", "error", "split", "summarise", "realisation_scales"]

FAMILIES = ("H1", "H2", "H3", "f", "zeta", "noise", "nl", "dc")
C_LOSS = 3.0
H_REL = 0.05
H_ABS = 0.2e-6  # [m]: below this an order amplitude is not resolved on a proximity probe
F_FLOOR = 0.25  # [Hz]
Z_FLOOR = 0.003
LN_RMS_SD = 0.15
NL_SD = 0.2  # [decades] a power ratio summed over ~12 periodogram bins


def residuals(meas: Features, mod: Features, spread: dict | None = None) -> dict[str, np.ndarray]:
    """Normalised residuals per family, each (2, B) (nan where either side has no estimate).

    ``spread``: extra realisation spreads per family ((2,) or (2, B)), combined with
    ``meas.scales`` by the larger of the two.
    """
    out = {}
    for k in range(meas.H.shape[1]):
        dh = np.abs(meas.H[:, k] - mod.H[:, k])
        s = np.sqrt(meas.H_sd[:, k] ** 2 + mod.H_sd[:, k] ** 2 + (H_REL * np.abs(meas.H[:, k])) ** 2 + H_ABS**2)
        out[f"H{k + 1}"] = dh / s
    sc = dict(meas.scales)
    for k, v in (spread or {}).items():
        sc[k] = v if k not in sc else np.fmax(_as_2b(sc[k]), _as_2b(v))
    fs_ = np.sqrt(np.nan_to_num(meas.f_sd) ** 2 + np.nan_to_num(mod.f_sd) ** 2 + F_FLOOR**2)
    out["f"] = (meas.f - mod.f) / _widen(fs_, sc.get("f"))
    zs = np.sqrt(np.nan_to_num(meas.zeta_sd) ** 2 + np.nan_to_num(mod.zeta_sd) ** 2 + Z_FLOOR**2)
    out["zeta"] = (meas.zeta - mod.zeta) / _widen(zs, sc.get("zeta"))
    s = np.sqrt(meas.dc_sd**2 + mod.dc_sd**2 + (H_REL * meas.dc) ** 2 + H_ABS**2)
    out["dc"] = (meas.dc - mod.dc) / s
    with np.errstate(divide="ignore", invalid="ignore"):
        out["noise"] = np.log(meas.rms / mod.rms) / _widen(LN_RMS_SD, sc.get("noise"))
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-nan slices: no estimate there
        out["nl"] = np.nanmean(meas.nl - mod.nl, axis=1) / _widen(NL_SD, sc.get("nl"))
    return out


def _as_2b(spread) -> np.ndarray:
    a = np.asarray(spread, float)
    return a[:, None] if a.ndim == 1 else a


def _widen(sd, spread):
    """The larger of an analytic sd (scalar or (2, B)) and a spread ((2,) per direction or (2, B))."""
    if spread is None:
        return sd
    return np.fmax(sd, _as_2b(spread))


def _robust_sd(d: np.ndarray) -> np.ndarray:
    """Per direction (axis 0): 1.4826 x the median absolute value of the finite entries, nan if none."""
    out = np.full(d.shape[0], np.nan)
    for i in range(d.shape[0]):
        v = d[i][np.isfinite(d[i])]
        if v.size >= 4:
            out[i] = 1.4826 * float(np.median(np.abs(v)))
    return out


def _local_rms(d: np.ndarray) -> np.ndarray:
    """(2, B) rms of the finite entries of d over bands b-1, b, b+1 (nan where none)."""
    sq = np.where(np.isfinite(d), d * d, 0.0)
    n = np.isfinite(d).astype(float)
    k = np.ones(3)
    num = np.stack([np.convolve(r, k, mode="same") for r in sq])
    cnt = np.stack([np.convolve(r, k, mode="same") for r in n])
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(cnt > 0, np.sqrt(num / np.maximum(cnt, 1)), np.nan)


def realisation_scales(a: Features, b: Features, per_band: bool = False) -> dict[str, np.ndarray]:
    """Spread of the noise-driven features between two realisations ``a``, ``b`` of one model.

    Returns per family ("noise", "nl", "f", "zeta") a (2,) robust sd of the band differences
    [the feature's units: ln rms, decades, Hz, -]; families without estimates are left out.
    ``per_band``: instead a (2, B) local spread, the rms of the differences over each band and its
    two neighbours (where a model scatters only in part of the run, e.g. a growing whirl).
    """
    with np.errstate(divide="ignore", invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        diffs = {"noise": np.log(a.rms / b.rms), "nl": np.nanmean(a.nl - b.nl, axis=1),
                 "f": a.f - b.f, "zeta": a.zeta - b.zeta}
    out = {}
    for name, d in diffs.items():
        if per_band:
            out[name] = _local_rms(d)
            continue
        s = _robust_sd(d)
        if np.all(np.isfinite(s)):
            out[name] = s
    return out


def _rho(r: np.ndarray) -> np.ndarray:
    return C_LOSS**2 * np.log1p((r / C_LOSS) ** 2)


def error(res: dict[str, np.ndarray], bands: np.ndarray | None = None, families=FAMILIES) -> float:
    """Mean over families of the mean robust loss over the selected bands (bool or index array)."""
    vals = []
    for name in families:
        r = res.get(name)
        if r is None:
            continue
        r = r if bands is None else r[:, bands]
        r = r[np.isfinite(r)]
        if r.size:
            vals.append(float(np.mean(_rho(r))))
    return float(np.mean(vals)) if vals else float("nan")


def split(n_bands: int) -> tuple[np.ndarray, np.ndarray]:
    """(fit, held-out) boolean masks: alternate bands."""
    idx = np.arange(n_bands)
    return idx % 2 == 0, idx % 2 == 1


def summarise(res: dict[str, np.ndarray], meas: Features, mod: Features, bands: np.ndarray | None = None) -> dict:
    """Where and by how much the model is wrong: per family the error, the worst band and numbers."""
    sel = np.ones(meas.omega.size, bool) if bands is None else bands
    out = {"error": error(res, sel), "families": {}}
    rpm = meas.omega * 60 / (2 * np.pi)
    for name in FAMILIES:
        r = res[name]
        rr = np.where(sel[None, :], r, np.nan)
        if not np.isfinite(rr).any():
            continue
        d, b = np.unravel_index(np.nanargmax(np.abs(rr)), rr.shape)
        fam = {"error": error(res, sel, (name,)), "worst_direction": "xy"[d], "worst_speed_rpm": float(rpm[b]),
               "worst_sigma": float(rr[d, b])}
        if name == "f":
            dm = meas.f - mod.f
            fam["mean_offset_hz"] = {"x": _nanmean(dm[0, sel]), "y": _nanmean(dm[1, sel])}
            fam["measured_median_hz"] = {"x": _nanmedian(meas.f[0, sel]), "y": _nanmedian(meas.f[1, sel])}
            fam["model_median_hz"] = {"x": _nanmedian(mod.f[0, sel]), "y": _nanmedian(mod.f[1, sel])}
        elif name == "zeta":
            fam["measured_median"] = {"x": _nanmedian(meas.zeta[0, sel]), "y": _nanmedian(meas.zeta[1, sel])}
            fam["model_median"] = {"x": _nanmedian(mod.zeta[0, sel]), "y": _nanmedian(mod.zeta[1, sel])}
        elif name.startswith("H"):
            k = int(name[1]) - 1
            fam["measured_max_um"] = {c: _nanmax(np.abs(meas.H[i, k, sel])) * 1e6 for i, c in enumerate("xy")}
            fam["model_max_um"] = {c: _nanmax(np.abs(mod.H[i, k, sel])) * 1e6 for i, c in enumerate("xy")}
        elif name == "dc":
            fam["measured_max_shift_um"] = {c: _nanmax(np.abs(meas.dc[i, sel])) * 1e6 for i, c in enumerate("xy")}
            fam["model_max_shift_um"] = {c: _nanmax(np.abs(mod.dc[i, sel])) * 1e6 for i, c in enumerate("xy")}
        elif name == "noise":
            fam["measured_median_um"] = {c: _nanmedian(meas.rms[i, sel]) * 1e6 for i, c in enumerate("xy")}
            fam["model_median_um"] = {c: _nanmedian(mod.rms[i, sel]) * 1e6 for i, c in enumerate("xy")}
        out["families"][name] = fam
    return out


def _nanmean(a):
    a = np.asarray(a, float)
    return float(np.nanmean(a)) if np.isfinite(a).any() else float("nan")


def _nanmedian(a):
    a = np.asarray(a, float)
    return float(np.nanmedian(a)) if np.isfinite(a).any() else float("nan")


def _nanmax(a):
    a = np.asarray(a, float)
    return float(np.nanmax(a)) if np.isfinite(a).any() else float("nan")
