"""The rotor's first mode found from the record: AR poles that stay put across model orders.

The band features use one AR(4) per 2 s band; with a strong 1X leakage (keyphasor timing at a low
sample rate) or coloured probe noise that single order spends a pole pair on the wrong thing and
the band pole is biased or lands near running speed. A physical mode is a pole that every order
finds again (the stabilisation diagram of operational modal analysis): here AR(p) for
p = 4, 6, ..., 12 is fitted to each band's residual (harmonics removed by the order fit), a pole
of order p counts as stable when order p + 2 has one within 1 % in frequency and 0.01 + 30 % in
damping ratio, poles locked to running speed (|f - k f_rot| < max(2 %, 1 Hz)) excluded. The mode
is the densest stable cluster (a +-5 % window slid over the stable frequencies) per direction;
its estimate is the median frequency of the cluster's bands, its standard error the robust sd
of those band medians over sqrt(bands) combined (root sum of squares) with the sd of the
cluster's median across AR orders (the model-order uncertainty: AR poles of a mode in white
probe noise are biased, the more so the lower the order).

Works on the decimated record (:mod:`service.diagnosis.resample`), so the answer does not depend
on the logger's rate.
"""
from __future__ import annotations

import numpy as np

__all__ = ["stable_mode", "ORDERS"]

ORDERS = (4, 6, 8, 10, 12)


def _poles(resid: np.ndarray, fs: float, fr: np.ndarray, p: int):
    from service.ident import batch
    from service.ident import poles as pm

    fit = batch.ar_fit(resid, p, method="covariance", demean=True)
    z = pm.ar_roots(fit.phi)                                     # (B, p)
    f, zeta = pm.z_to_fzeta(z, fs)
    ok = (z.imag > 0) & (f >= 2.0) & (f <= 0.45 * fs) & (zeta > 0) & (zeta < 0.3)
    k = np.maximum(np.round(f / fr[:, None]), 1)
    ok &= np.abs(f - k * fr[:, None]) >= np.maximum(0.02 * f, 1.0)
    return np.where(ok, f, np.nan), np.where(ok, zeta, np.nan)


def stable_mode(resid: np.ndarray, fs: float, f_rot: np.ndarray) -> dict:
    """First mode per direction from band residuals ``resid`` (2, B, n) [m] at ``fs`` [Hz], band
    running speeds ``f_rot`` (B,) [Hz]. Returns ``{"f_hz": (2,), "se_hz": (2,), "bands": (2,)}``
    (nan where no stable pole)."""
    out_f, out_se, out_n = np.full(2, np.nan), np.full(2, np.nan), np.zeros(2, int)
    for d in range(resid.shape[0]):
        fits = [_poles(resid[d], fs, f_rot, p) for p in ORDERS]
        stable_f = [[] for _ in range(resid.shape[1])]
        by_order = [[] for _ in fits[:-1]]
        for j, ((f1, z1), (f2, z2)) in enumerate(zip(fits[:-1], fits[1:])):
            for b in range(resid.shape[1]):
                for fa, za in zip(f1[b], z1[b]):
                    if not np.isfinite(fa):
                        continue
                    m = np.abs(f2[b] - fa) < 0.01 * fa
                    m &= np.abs(z2[b] - za) < 0.01 + 0.3 * za
                    if m.any():
                        stable_f[b].append(fa)
                        by_order[j].append(fa)
        allf = np.array([f for fb in stable_f for f in fb])
        if allf.size < 3:
            continue
        # densest +-5 % window, counted in bands (a band votes once per window)
        grid = np.unique(allf)
        votes = [sum(any(abs(f - g) <= 0.05 * g for f in fb) for fb in stable_f) for g in grid]
        g = grid[int(np.argmax(votes))]
        per_band = np.array([np.median([f for f in fb if abs(f - g) <= 0.05 * g]) for fb in stable_f
                             if any(abs(f - g) <= 0.05 * g for f in fb)])
        med = float(np.median(per_band))
        out_f[d] = med
        stat = 1.4826 * float(np.median(np.abs(per_band - med))) / np.sqrt(per_band.size)
        # model-order part: how far the cluster's median moves from one AR order to the next
        om = [np.median([f for f in fo if abs(f - g) <= 0.05 * g]) for fo in by_order
              if any(abs(f - g) <= 0.05 * g for f in fo)]
        sys_ = float(np.std(om, ddof=1)) if len(om) >= 2 else 0.0
        out_se[d] = float(np.hypot(stat, sys_))
        out_n[d] = per_band.size
    return {"f_hz": out_f, "se_hz": out_se, "bands": out_n}
