"""The model side: nominal reduced model from the FE rig, simulate-and-extract along a measured run.

``nominal_reduced(rig)`` takes the first bending mode of the FE rotor (``service.physics.modal``)
(and, with ``second_mode``, the forced 1X of the next pair):
f0 and zeta from the Campbell diagram at zero speed, and the unbalance response scale e from a
least-squares fit of the single-mode response to the FE Bode at the probe,
    X(W) ~ e W^2 / (w0^2 - W^2 + 2 j zeta w0 W)      (W below 1.5 w0, where the first mode rules).

``Run`` holds what the measured record fixes for every model evaluation: the shaft angle and speed
(from the keyphasor), the sample rate, the band layout and the noise seed (common random numbers).
``Run.features(model)`` simulates the model along the measured speed profile and extracts its
features on the measured bands; ``fit_linear`` then fits what enters the features linearly (the
complex unbalance scale alpha and the constant probe runout vectors R1, R2 per direction):
    H1_meas ~ alpha H1_mod + R1,     H2_meas ~ H2_mod + R2.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

from service.diagnosis.features import Bands, Features, extract
from service.diagnosis.reduced import Reduced, simulate

__all__ = ["nominal_reduced", "Run", "fit_linear", "apply_linear"]


@lru_cache(maxsize=8)
def _nominal_cached(rig_key: str, second_mode: bool = True) -> Reduced:
    from service.physics.rig import load_rig

    rig = load_rig(rig_key)
    m = _one_mode(rig)
    return _with_second_mode(rig, m) if second_mode else m


def _with_second_mode(rig, m: Reduced) -> Reduced:
    """``m`` with the FE rig's second bending pair (``Reduced.f2`` ...): f2, zeta2 from the Campbell
    diagram at standstill; e2 / e from the FE Bode between 1.5 f0 and 0.8 f2, where the first mode's
    mass line no longer explains it (least squares of the residual X - e g1 on g2); r from the two
    pairs' frequency^2 splits under a support ratio of 1.2 (ln split / ln 1.2 of each)."""
    from service.physics.faults import SupportAnisotropy
    from service.physics.modal import campbell, unbalance_response

    c0 = campbell(rig, [0.0], n_modes=4)
    f2, z2 = float(np.nanmean(c0.freq_hz[0, 2:4])), float(np.nanmean(c0.zeta[0, 2:4]))
    if not (np.isfinite(f2) and f2 > 1.6 * m.f0):
        return m
    try:
        ca = campbell(rig, [0.0], n_modes=4, faults=(SupportAnisotropy(ratio=1.2),))
        s1, s2 = (np.log((ca.freq_hz[0, k + 1] / ca.freq_hz[0, k]) ** 2) / np.log(1.2) for k in (0, 2))
        r = float(s2 / s1) if s1 > 1e-6 else 1.0
    except ValueError:  # no linear support to make anisotropic: the ratio is unknown, take 1
        r = 1.0
    sp, X, _ = unbalance_response(rig, np.linspace(1.5 * m.f0, 0.8 * f2, 40) * 60)
    W, w0, w2 = sp * 2 * np.pi / 60, m.w0, 2 * np.pi * f2
    g1 = W**2 / (w0**2 - W**2 + 2j * m.zeta * w0 * W)
    g2 = W**2 / (w2**2 - W**2 + 2j * z2 * w2 * W)
    e2 = complex(np.vdot(g2, X - m.ecc * g1) / np.vdot(g2, g2))
    return m.with_(f2=f2, zeta2=max(z2, 1e-3), mode2=e2 / complex(m.ecc), split2=r)


def _one_mode(rig) -> Reduced:
    from service.physics.modal import campbell, unbalance_response

    c = campbell(rig, [0.0], n_modes=2)
    f0 = float(np.nanmean(c.freq_hz[0, :2]))
    zeta = float(np.nanmean(c.zeta[0, :2]))
    rpm_max = 60 * 1.5 * f0
    sp, X, Y = unbalance_response(rig, np.linspace(0.05, 1.0, 40) * rpm_max)
    W = sp * 2 * np.pi / 60
    w0 = 2 * np.pi * f0
    g = W**2 / (w0**2 - W**2 + 2j * zeta * w0 * W)
    ecc = complex(np.vdot(g, X) / np.vdot(g, g))
    # force noise: the rig's broadband force at the disk, as a modal acceleration of the same mode
    # (scale it like the unbalance: unit mass of rotor per unit modal response)
    m_eff = sum(d.mass for d in rig.disks) or 1.0
    me = sum(u.mass * u.radius for u in rig.unbalances)
    scale = abs(ecc) * m_eff / me if me > 0 else 1.0
    return Reduced(f0=f0, zeta=max(zeta, 1e-3), ecc=ecc, force_noise=rig.force_noise / m_eff * scale)


def nominal_reduced(rig, second_mode: bool = True) -> Reduced:
    """Probe-equivalent nominal model of a rig (name, path or :class:`service.physics.rig.Rig`).

    ``second_mode`` (default since 24 Dec 2026, #14): also the next bending pair's forced 1X
    (:func:`_with_second_mode`); False gives the one-mode model the thresholds were first tuned on
    (docs/diagnosis.md, "A second mode at the probe")."""
    from service.physics.rig import Rig

    if isinstance(rig, Rig):
        return _nominal_cached.__wrapped__(rig.source or rig.name, second_mode)
    return _nominal_cached(str(rig), second_mode)


@dataclass
class Run:
    """A measured run's timing: everything a model evaluation shares with the measurement."""

    t: np.ndarray
    phi: np.ndarray
    omega: np.ndarray
    fs: float
    bands: Bands
    seed: int = 12345
    evaluations: int = 0

    def features(self, model: Reduced, seed: int | None = None) -> Features:
        """Features of ``model`` along this run; ``seed`` overrides the common noise seed."""
        self.evaluations += 1
        x, y = simulate(model, self.phi, self.omega, self.fs, seed=self.seed if seed is None else seed)
        return extract(self.t, x, y, self.phi, self.omega, self.bands)


@dataclass(frozen=True)
class Linear:
    alpha: complex = 1.0 + 0j
    R1: tuple = (0j, 0j)
    R2: tuple = (0j, 0j)


def order_weight(meas: Features, k: int) -> np.ndarray:
    """1 / sd of the measured kX amplitude (k from 0), with the score's relative and absolute floors."""
    s = np.sqrt(meas.H_sd[:, k] ** 2 + (0.05 * np.abs(meas.H[:, k])) ** 2 + (0.2e-6) ** 2)
    return 1.0 / s


def fit_linear(meas: Features, mod: Features, mask: np.ndarray, runout: bool = True) -> Linear:
    """Weighted least squares of alpha (complex unbalance scale) and the runout vectors on ``mask``."""
    rows, rhs = [], []
    w = order_weight(meas, 0)
    for d in range(2):
        ok = mask & np.isfinite(meas.H[d, 0]) & np.isfinite(mod.H[d, 0])
        for b in np.flatnonzero(ok):
            r = np.zeros(3, complex)
            r[0] = mod.H[d, 0, b]
            if runout:
                r[1 + d] = 1.0
            rows.append(w[d, b] * r)
            rhs.append(w[d, b] * meas.H[d, 0, b])
    if not rows:
        return Linear()
    A = np.array(rows)
    if not runout:
        A = A[:, :1]
    sol, *_ = np.linalg.lstsq(A, np.array(rhs), rcond=None)
    alpha = complex(sol[0])
    R1 = (complex(sol[1]), complex(sol[2])) if runout else (0j, 0j)
    R2 = [0j, 0j]
    if runout:
        w2 = order_weight(meas, 1)
        for d in range(2):
            ok = mask & np.isfinite(meas.H[d, 1]) & np.isfinite(mod.H[d, 1])
            if ok.any():
                ww = w2[d, ok] ** 2
                R2[d] = complex(np.sum(ww * (meas.H[d, 1, ok] - mod.H[d, 1, ok])) / np.sum(ww))
    return Linear(alpha, R1, tuple(R2))


def apply_linear(mod: Features, lin: Linear) -> Features:
    """The model's features with alpha and runout applied (alpha scales every order: linear model)."""
    H = mod.H.copy()
    H[:, 0] = lin.alpha * H[:, 0] + np.array(lin.R1)[:, None]
    H[:, 1] = lin.alpha * H[:, 1] + np.array(lin.R2)[:, None]
    H[:, 2:] = lin.alpha * H[:, 2:]
    return replace(mod, H=H)
