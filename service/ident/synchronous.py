"""Order tracking: the 1X, 2X, ... complex amplitude of a displacement signal referred to the
keyphasor, from the shaft angle (issue #16).

Model (least squares on the shaft angle theta [rad], 0 at the keyphasor pulse):

    s(t) = c0 + sum_k (a_k cos(k theta) + b_k sin(k theta)) + r(t),     H_k = a_k - j b_k  [m]

so that the order-k component is ``Re(H_k exp(j k theta)) = A_k cos(k theta - phi_k)`` with

* amplitude ``A_k = |H_k|`` [m] (zero to peak, the unit of the signal: metres inside PoleWatch);
* phase ``phi_k = -arg H_k = atan2(b_k, a_k)`` [rad], wrapped to [0, 2 pi): the **phase lag** of the
  component's positive peak after the keyphasor pulse, in k-X degrees at the API edge (the convention
  of the transient-analysis tools: the 1X phase lag grows by ~90 deg through a critical speed and by
  ~180 deg across it). The same H_k as :mod:`service.diagnosis.features` and the Bode reader.

The fit uses the angle itself, not a frequency: a speed ramp within the window is no error (the
regressors follow the shaft), and the window need not hold an integer number of turns. At constant
speed over an integer number of turns it equals the FFT bin (``H_k = 2 X[m] / n``, tests).

Standard deviations: each of Re H_k and Im H_k has sd ``sqrt(S_r(k f_rot) / T)``, with ``S_r`` the
one-sided PSD [m^2/Hz] of the fit residual near ``k f_rot`` (the free bins within 3 Hz, at least
the 16 nearest) and ``T`` the window length [s]: a sinusoid of known frequency in coloured noise.
The noise-driven free vibration of a lightly damped rotor is far from white, and the residual's
overall variance would understate the error near a resonance. Bins within 2 bins of 0 and of every
fitted order are not free: the fit has emptied them. For white noise this equals the ordinary
least-squares sd ``sqrt(2 sigma^2 / n)``; +-2 sd covers 93-95 % (the PSD is itself estimated from
~16 bins). Limitation: noise within 2 bins of ``k f_rot`` (a resonance sitting on the order, 2 Hz
in a 1 s window) is in that notch and not seen, so the sd is then too small. ``sd(A_k) ~ sd`` and
``sd(phi_k) ~ sd / A_k`` (first order, capped at pi).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ORDERS", "MIN_TURNS", "OrderVectors", "order_lsq", "complex_orders", "synchronous", "lag_phase"]

ORDERS = (1, 2)      # the orders the worker keeps
MIN_TURNS = 2.0      # fewer known turns in a window: no order vectors (nothing to refer to)
ALIAS = 0.45         # orders above this fraction of fs are not estimated [x fs]
NEAR_HZ = 3.0        # half width of the residual PSD band around k f_rot [Hz]
BAND_BINS = 16       # but at least this many bins: the PSD estimate needs degrees of freedom
NOTCH_BINS = 2       # bins next to k f_rot left out of that band (the fit emptied them)


def order_lsq(phi: np.ndarray, sig: np.ndarray, orders: int | tuple[int, ...] = (1, 2),
              weight: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Least squares of ``sig`` on ``[1, cos(k phi), sin(k phi)]``, batched.

    phi: (B, n) shaft angle [rad] per batch (band or window); sig: (D, B, n) signals (D directions
    or channels); orders: K, meaning 1..K, or a tuple of orders; weight: (D, B, n) 0/1 row weights
    (0 drops a sample, e.g. a NaN) or None. Returns (coef (D, B, 1 + 2K) as [c0, a_1, b_1, ...],
    residual (D, B, n), zero where the weight is 0). Shared by the per-window worker path and
    :func:`service.diagnosis.features.extract` (per speed band).
    """
    ks = tuple(range(1, orders + 1)) if isinstance(orders, int) else tuple(orders)
    cols = [np.ones_like(phi)]
    for k in ks:
        cols += [np.cos(k * phi), np.sin(k * phi)]
    A = np.stack(cols, axis=-1)                                  # (B, n, 1 + 2K)
    if weight is None:
        G = np.einsum("bti,btj->bij", A, A)[None]                # (1, B, p, p)
        rhs = np.einsum("bti,dbt->dbi", A, sig)
        coef = np.linalg.solve(G, rhs[..., None])[..., 0]        # (D, B, 1 + 2K)
        return coef, sig - np.einsum("bti,dbi->dbt", A, coef)
    w = np.asarray(weight, float)
    s = np.where(w > 0, sig, 0.0)
    G = np.einsum("dbt,bti,btj->dbij", w, A, A)
    rhs = np.einsum("dbt,bti,dbt->dbi", w, A, s)
    coef = np.linalg.solve(G, rhs[..., None])[..., 0]
    return coef, np.where(w > 0, s - np.einsum("bti,dbi->dbt", A, coef), 0.0)


def complex_orders(coef: np.ndarray) -> np.ndarray:
    """[c0, a_1, b_1, a_2, b_2, ...] (..., 1 + 2K) -> H_k = a_k - j b_k (..., K) [m]."""
    return coef[..., 1::2] - 1j * coef[..., 2::2]


def lag_phase(H: np.ndarray | complex) -> np.ndarray:
    """Phase lag [rad] in [0, 2 pi) of complex order amplitudes H (``-arg H``)."""
    return np.mod(-np.angle(H), 2 * np.pi)


@dataclass(frozen=True)
class OrderVectors:
    """Order vectors of the C channels of one window; see the module docstring for conventions."""

    orders: tuple[int, ...]
    H: np.ndarray           # (C, K) complex amplitude [m]; 0 where not valid
    sd: np.ndarray          # (C, K) sd of Re H and of Im H [m]
    mean: np.ndarray        # (C,) c0 [m]
    valid: np.ndarray       # (C, K) bool: estimated (enough turns, below aliasing, finite)
    speed_rpm: float        # mean speed from the angle [rpm]
    turns: float            # known turns in the window

    @property
    def amp(self) -> np.ndarray:
        """(C, K) amplitude |H| [m] (zero to peak)."""
        return np.abs(self.H)

    @property
    def phase(self) -> np.ndarray:
        """(C, K) phase lag [rad] in [0, 2 pi)."""
        return lag_phase(self.H)

    @property
    def amp_sd(self) -> np.ndarray:
        return self.sd

    @property
    def phase_sd(self) -> np.ndarray:
        """(C, K) phase sd [rad], sd / |H| (first order), at most pi."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.minimum(np.where(self.amp > 0, self.sd / self.amp, np.pi), np.pi)


def _unwrap_angle(angle: np.ndarray) -> np.ndarray:
    """The wire's angle is wrapped to [0, 2 pi); unwrap the finite samples (NaN stay NaN)."""
    a = np.asarray(angle, float).copy()
    fin = np.isfinite(a)
    if fin.sum() >= 2:
        a[fin] = np.unwrap(a[fin])
    return a


def synchronous(signals: np.ndarray, angle: np.ndarray, fs: float,
                orders: tuple[int, ...] = ORDERS) -> OrderVectors | None:
    """Order vectors of ``signals`` (C, n) [m] referred to ``angle`` (n,) [rad] at ``fs`` [Hz].

    Samples where the angle or a channel is not finite are left out (of that channel). None when
    the window holds fewer than :data:`MIN_TURNS` known turns (a stopped shaft, no keyphasor): there
    is no order component to speak of. An order above ``0.45 fs`` or a channel with too few finite
    samples is marked not valid (H = 0, sd = inf)."""
    sig = np.atleast_2d(np.asarray(signals, float))
    C, n = sig.shape
    th = _unwrap_angle(angle)
    if th.shape != (n,):
        raise ValueError(f"angle has shape {th.shape}, the signals have {n} samples")
    if not (np.isfinite(fs) and fs > 0):
        raise ValueError(f"sampling frequency must be a positive number of Hz, not {fs!r}")
    fin = np.flatnonzero(np.isfinite(th))
    turns = float((th[fin[-1]] - th[fin[0]]) / (2 * np.pi)) if fin.size >= 2 else 0.0
    if not turns >= MIN_TURNS:
        return None
    duration = (fin[-1] - fin[0]) / fs
    f_rot = turns / duration
    ks = tuple(int(k) for k in orders)
    K = len(ks)
    w = np.isfinite(sig) & np.isfinite(th)[None, :]
    phi = np.where(np.isfinite(th), th, 0.0)[None, :]
    enough = w.sum(axis=1) >= max(3 * (1 + 2 * K), n // 2)
    valid = np.repeat(enough[:, None], K, axis=1) & (np.asarray(ks)[None, :] * f_rot <= ALIAS * fs)
    H = np.zeros((C, K), complex)
    sd = np.full((C, K), np.inf)
    mean = np.zeros(C)
    if enough.any():
        weight = None if w.all() else w[:, None, :].astype(float)
        coef, resid = order_lsq(phi, np.where(w, sig, 0.0)[:, None, :], ks, weight)
        H = np.where(valid, complex_orders(coef[:, 0]), 0.0)
        mean = np.where(enough, coef[:, 0, 0], 0.0)
        sd = np.where(valid, _residual_sd(resid[:, 0], w, fs, f_rot, ks), np.inf)
        valid &= np.isfinite(H) & np.isfinite(sd)
        H = np.where(valid, H, 0.0)
    return OrderVectors(ks, H, sd, mean, valid, float(60.0 * f_rot), turns)


def _residual_sd(resid: np.ndarray, w: np.ndarray, fs: float, f_rot: float, ks: tuple[int, ...]) -> np.ndarray:
    """(C, K) sd of Re/Im H_k: sqrt(S_r(k f_rot) / T), the residual PSD near k f_rot without the
    fit's notch (module docstring). Left-out samples count as zeros, T as the kept samples' time."""
    C, n = resid.shape
    han = np.hanning(n)
    R = np.fft.rfft(resid * han, axis=-1)
    S = 2.0 * np.abs(R) ** 2 / (fs * np.sum(han**2))         # one-sided PSD [m^2/Hz]
    kept = np.maximum(w.sum(axis=1), 1)
    S *= n / kept[:, None]                                     # zeros in the gaps dilute the PSD
    T = kept / fs
    fq = np.fft.rfftfreq(n, 1.0 / fs)
    df = fq[1]
    # the fit emptied the residual near 0 and near every fitted order: those bins say nothing
    notched = fq < NOTCH_BINS * df
    for k in ks:
        notched |= np.abs(fq - k * f_rot) < NOTCH_BINS * df
    out = np.empty((C, len(ks)))
    free = np.flatnonzero(~notched)
    for j, k in enumerate(ks):
        dist = np.abs(fq[free] - k * f_rot)
        # the free bins within NEAR_HZ, and at least the BAND_BINS nearest (some degrees of freedom)
        m = max(int(np.sum(dist <= NEAR_HZ)), BAND_BINS)
        band = free[np.argsort(dist, kind="stable")[:m]]
        if band.size == 0:
            out[:, j] = np.inf
            continue
        out[:, j] = np.sqrt(S[:, band].mean(axis=1) / T)
    return out
