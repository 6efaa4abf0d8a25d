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

__all__ = ["ORDERS", "MIN_TURNS", "OrderVectors", "BatchVectors", "order_lsq", "complex_orders", "synchronous",
           "synchronous_batch", "lag_phase"]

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
    # cos/sin(k phi) by the angle-addition recurrence from one cos and one sin: the trigonometric
    # functions were most of the worker's cost, products are cheap
    c1, s1 = np.cos(phi), np.sin(phi)
    harm = {1: (c1, s1)}
    ck, sk = c1, s1
    for k in range(2, max(ks) + 1):
        ck, sk = ck * c1 - sk * s1, sk * c1 + ck * s1
        harm[k] = (ck, sk)
    A = np.empty(phi.shape + (1 + 2 * len(ks),))                # (B, n, p), p = 1 + 2K
    A[..., 0] = 1.0
    for j, k in enumerate(ks):
        A[..., 1 + 2 * j], A[..., 2 + 2 * j] = harm[k]
    At = np.swapaxes(A, -1, -2)                                  # (B, p, n)
    # batched BLAS products (matmul), not einsum: the worker fits a whole transaction's windows at once
    if weight is None:
        G = (At @ A)[None]                                       # (1, B, p, p)
        rhs = At[None] @ sig[..., None]                          # (D, B, p, 1)
        coef = np.linalg.solve(G, rhs)                           # (D, B, p, 1)
        return coef[..., 0], sig - (A[None] @ coef)[..., 0]
    w = np.asarray(weight, float)
    s = np.where(w > 0, sig, 0.0)
    G = (At[None] * w[..., None, :]) @ A[None]                   # (D, B, p, p)
    coef = np.linalg.solve(G, At[None] @ (w * s)[..., None])
    return coef[..., 0], np.where(w > 0, s - (A[None] @ coef)[..., 0], 0.0)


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


def _check(fs: float) -> None:
    if not (np.isfinite(fs) and fs > 0):
        raise ValueError(f"sampling frequency must be a positive number of Hz, not {fs!r}")


def synchronous(signals: np.ndarray, angle: np.ndarray, fs: float,
                orders: tuple[int, ...] = ORDERS) -> OrderVectors | None:
    """Order vectors of ``signals`` (C, n) [m] referred to ``angle`` (n,) [rad] at ``fs`` [Hz].

    Samples where the angle or a channel is not finite are left out (of that channel). None when
    the window holds fewer than :data:`MIN_TURNS` known turns (a stopped shaft, no keyphasor): there
    is no order component to speak of. An order above ``0.45 fs`` or a channel with too few finite
    samples is marked not valid (H = 0, sd = inf). :func:`synchronous_batch` does many windows at
    once (the worker's path)."""
    sig = np.atleast_2d(np.asarray(signals, float))
    C, n = sig.shape
    th = _unwrap_angle(angle)
    if th.shape != (n,):
        raise ValueError(f"angle has shape {th.shape}, the signals have {n} samples")
    _check(fs)
    fin = np.flatnonzero(np.isfinite(th))
    turns = float((th[fin[-1]] - th[fin[0]]) / (2 * np.pi)) if fin.size >= 2 else 0.0
    if not turns >= MIN_TURNS:
        return None
    f_rot = turns / ((fin[-1] - fin[0]) / fs)
    w = np.isfinite(sig) & np.isfinite(th)[None, :]
    phi = np.where(np.isfinite(th), th, 0.0)[None, :]
    H, sd, mean, valid = _fit(phi, np.where(w, sig, 0.0)[:, None, :], None if w.all() else w[:, None, :], fs,
                              np.array([f_rot]), tuple(int(k) for k in orders))
    return OrderVectors(tuple(int(k) for k in orders), H[:, 0], sd[:, 0], mean[:, 0], valid[:, 0],
                        float(60.0 * f_rot), turns)


@dataclass(frozen=True)
class BatchVectors:
    """Order vectors of B windows of C channels: arrays (B, C, K) as in :class:`OrderVectors`;
    ``has`` (B,) False where a window turned fewer than :data:`MIN_TURNS` times (all else empty)."""

    orders: tuple[int, ...]
    H: np.ndarray
    sd: np.ndarray
    valid: np.ndarray
    speed_rpm: np.ndarray   # (B,) [rpm]
    has: np.ndarray         # (B,) bool

    @property
    def phase(self) -> np.ndarray:
        return lag_phase(self.H)

    @property
    def phase_sd(self) -> np.ndarray:
        amp = np.abs(self.H)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.minimum(np.where(amp > 0, self.sd / amp, np.pi), np.pi)


def synchronous_batch(signals: np.ndarray, angle: np.ndarray, fs: float,
                      orders: tuple[int, ...] = ORDERS) -> BatchVectors:
    """:func:`synchronous` of B windows at once: ``signals`` (B, C, n), ``angle`` (B, n), all
    finite (a window with a NaN goes through :func:`synchronous`), the same ``fs``. One set of
    array operations for the batch: per window a few microseconds instead of a few hundred."""
    sig = np.asarray(signals, float)
    B, C, n = sig.shape
    if np.shape(angle) != (B, n):
        raise ValueError(f"angle has shape {np.shape(angle)}, the signals {(B, C, n)}")
    _check(fs)
    a = np.asarray(angle, float)
    # unwrap: the wire's angle wraps once per turn, so a step below -pi is a new turn (np.unwrap, cheaper)
    th = a + 2 * np.pi * np.concatenate([np.zeros((B, 1)), np.cumsum(np.diff(a, axis=-1) < -np.pi, axis=-1)], -1)
    if not (np.isfinite(th).all() and np.isfinite(sig).all()):
        raise ValueError("synchronous_batch needs finite samples; give windows with gaps to synchronous()")
    ks = tuple(int(k) for k in orders)
    turns = (th[:, -1] - th[:, 0]) / (2 * np.pi)
    has = turns >= MIN_TURNS
    f_rot = np.where(has, turns, 0.0) / ((n - 1) / fs)
    H = np.zeros((B, C, len(ks)), complex)
    sd = np.full(H.shape, np.inf)
    valid = np.zeros(H.shape, bool)
    if has.any():
        h, s, _, v = _fit(th[has], np.moveaxis(sig[has], 1, 0), None, fs, f_rot[has], ks)
        H[has], sd[has], valid[has] = np.moveaxis(h, 0, 1), np.moveaxis(s, 0, 1), np.moveaxis(v, 0, 1)
    return BatchVectors(ks, H, sd, valid, 60.0 * f_rot, has)


def _fit(phi: np.ndarray, sig: np.ndarray, w: np.ndarray | None, fs: float, f_rot: np.ndarray,
         ks: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Order fit and sd of B windows: phi (B, n), sig (C, B, n) (zeros where w is 0), w (C, B, n)
    0/1 or None (all kept), f_rot (B,) [Hz]. Returns H, sd, valid (C, B, K) and mean (C, B)."""
    C, B, n = sig.shape
    K = len(ks)
    kept = np.full((C, B), n) if w is None else w.sum(axis=-1)
    enough = kept >= max(3 * (1 + 2 * K), n // 2)                           # (C, B)
    valid = enough[..., None] & (np.asarray(ks)[None, None, :] * f_rot[None, :, None] <= ALIAS * fs)
    H = np.zeros((C, B, K), complex)
    sd = np.full((C, B, K), np.inf)
    mean = np.zeros((C, B))
    if not enough.any():
        return H, sd, mean, valid
    weight = None if w is None else w.astype(float)
    if weight is not None:
        weight[~enough] = 1.0  # a channel without enough samples: any solvable system, discarded below
    coef, resid = order_lsq(phi, sig, ks, weight)
    H = complex_orders(coef)
    mean = np.where(enough, coef[..., 0], 0.0)
    sd = _residual_sd(resid, np.maximum(kept, 1), fs, f_rot, ks)
    valid &= np.isfinite(H) & np.isfinite(sd)
    return np.where(valid, H, 0.0), np.where(valid, sd, np.inf), mean, valid


def _residual_sd(resid: np.ndarray, kept: np.ndarray, fs: float, f_rot: np.ndarray, ks: tuple[int, ...]) -> np.ndarray:
    """(C, B, K) sd of Re/Im H_k: sqrt(S_r(k f_rot) / T), the residual PSD near k f_rot without the
    fit's notches (module docstring). Left-out samples count as zeros, T as the kept samples' time."""
    C, B, n = resid.shape
    han = np.hanning(n)
    R = np.fft.rfft(resid * han, axis=-1)
    S = 2.0 * np.abs(R) ** 2 / (fs * np.sum(han**2))         # (C, B, F) one-sided PSD [m^2/Hz]
    S *= (n / kept)[..., None]                                 # zeros in the gaps dilute the PSD
    T = kept / fs                                              # (C, B)
    fq = np.fft.rfftfreq(n, 1.0 / fs)
    df = fq[1]
    fk = np.asarray(ks, float)[None, :] * f_rot[:, None]       # (B, K)
    # the fit emptied the residual near 0 and near every fitted order: those bins say nothing
    dist = np.abs(fq[None, None, :] - fk[..., None])           # (B, K, F)
    notched = (fq < NOTCH_BINS * df)[None, :] | (dist < NOTCH_BINS * df).any(axis=1)   # (B, F)
    dist = np.where(notched[:, None, :], np.inf, dist)
    # the free bins within NEAR_HZ, and at least the BAND_BINS nearest (some degrees of freedom)
    m = np.maximum((dist <= NEAR_HZ).sum(axis=-1), BAND_BINS)  # (B, K)
    rank = np.argsort(np.argsort(dist, axis=-1, kind="stable"), axis=-1, kind="stable")
    band = (rank < m[..., None]) & np.isfinite(dist)          # (B, K, F)
    cnt = band.sum(axis=-1)                                    # (B, K)
    mean_s = np.einsum("cbf,bkf->cbk", S, band.astype(float)) / np.maximum(cnt, 1)[None]
    return np.where(cnt[None] > 0, np.sqrt(mean_s / T[..., None]), np.inf)
