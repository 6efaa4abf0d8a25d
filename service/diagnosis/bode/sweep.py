"""Per-revolution 1X of a linear rotor swept along a measured speed profile (run-up or coastdown).

A measured 1X Bode of a fast run-up is not the steady-state unbalance response: a lightly damped
mode passed in a fraction of a second keeps ringing at its own frequency, and the once-per-turn
1X estimate beats against it (the amplitude swings up and down above the critical, the peak
moves up with the sweep rate). This module reproduces the measurement instead of idealising it:

1. time base from the rows (one row per revolution, ``rpm`` = 60 / revolution time): revolution
   i spans [t_i, t_i+1], t_i+1 - t_i = 60 / rpm_i, shaft angle phi(t_i) = 2 pi i (the keyphasor),
   phi(t) monotone cubic (PCHIP) between, W = phi', W' = phi''; a lead-in of constant speed lets
   the start-up transient of the simulation die out before the first row;
2. the unbalance force of a unit mass-eccentricity, f(t) = (W^2 - j W') exp(j phi) (x + j y
   form), drives first-order complex modal states eta' = lambda eta + b f, advanced exactly for a
   force linear over each step (scipy.signal.lfilter);
3. the per-revolution 1X of the real response x(t): X_i = 2 mean over revolution i of
   x exp(-j phi), the estimate the keyphasor-referenced measurement makes.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.signal import lfilter

__all__ = ["SweepGrid", "first_order", "oscillator_1x", "per_rev_1x", "sweep_grid"]


@dataclass
class SweepGrid:
    t: np.ndarray  # [s] uniform samples
    phi: np.ndarray  # shaft angle [rad]
    omega: np.ndarray  # [rad/s]
    domega: np.ndarray  # [rad/s^2]
    rev: np.ndarray  # revolution index of each sample (-1: lead-in)
    n_rev: int
    h: float  # step [s]

    def force(self) -> np.ndarray:
        """(W^2 - j W') exp(j phi): the x + j y unbalance force per unit m e [N / (kg m)]."""
        return (self.omega**2 - 1j * self.domega) * np.exp(1j * self.phi)


def sweep_grid(rpm, *, samples_per_rev: int = 48, lead_s: float = 3.0) -> SweepGrid:
    """Uniform time grid for rows of one revolution each at ``rpm`` [rpm] (see module docstring)."""
    rpm = np.asarray(rpm, float)
    if rpm.ndim != 1 or rpm.size < 4 or not np.all(np.isfinite(rpm)) or np.any(rpm <= 0):
        raise ValueError("rpm must be a 1-D array of >= 4 positive finite speeds, one per revolution")
    T = 60.0 / rpm
    tb = np.concatenate([[0.0], np.cumsum(T)])
    # lead-in revolutions at the first speed
    n_lead = int(np.ceil(lead_s / T[0]))
    tb = np.concatenate([-T[0] * np.arange(n_lead, 0, -1), tb])
    phb = 2 * np.pi * np.arange(-n_lead, rpm.size + 1)
    spline = PchipInterpolator(tb, phb)
    h = float(np.min(T)) / samples_per_rev
    t = np.arange(tb[0], tb[-1], h)
    phi = spline(t)
    om = spline.derivative(1)(t)
    dom = spline.derivative(2)(t)
    rev = np.searchsorted(tb, t, side="right") - 1 - n_lead
    return SweepGrid(t=t, phi=phi, omega=om, domega=dom, rev=rev, n_rev=rpm.size, h=h)


def per_rev_1x(grid: SweepGrid, x: np.ndarray) -> np.ndarray:
    """X_i = 2 mean_{revolution i} x exp(-j phi) for every revolution; x real, shape (..., n_t)."""
    x = np.atleast_2d(x)
    ok = grid.rev >= 0
    z = x[:, ok] * np.exp(-1j * grid.phi[ok])
    idx = grid.rev[ok]
    cnt = np.bincount(idx, minlength=grid.n_rev)
    out = np.empty((x.shape[0], grid.n_rev), complex)
    for r in range(x.shape[0]):
        out[r] = 2 * (np.bincount(idx, z[r].real, grid.n_rev) + 1j * np.bincount(idx, z[r].imag, grid.n_rev)) / np.maximum(cnt, 1)
    return out


def first_order(lam: complex, u: np.ndarray, h: float) -> np.ndarray:
    """eta' = lam eta + u(t), u linear between samples, eta(t0) = 0: exact samples of eta."""
    e = np.exp(lam * h)
    # for u linear over [0, h]: eta1 = e eta0 + b0 u0 + b1 u1
    lh = lam * h
    if abs(lh) < 1e-6:
        b0 = b1 = h / 2
    else:
        b1 = h * (e - 1 - lh) / lh**2
        b0 = h * ((e - 1) / lh) - b1
    return lfilter([b1, b0], [1.0, -e], u)


def oscillator_1x(grid: SweepGrid, wn, zeta) -> np.ndarray:
    """Per-revolution 1X of unit-residue modal oscillators along the sweep.

    For each mode k: q'' + 2 zeta w q' + w^2 q = f(t) (complex force of :meth:`SweepGrid.force`);
    returns B of shape (2 K, n_rev): rows 2k and 2k+1 the 1X of Re(q_k) and of -Im(q_k), so that a
    complex residue a_k = p + j s contributes p B[2k] + s B[2k+1] (x = Re(a q) = p Re q - s Im q).
    In steady state at constant W the 1X of Re(a q) is a W^2 / (w^2 - W^2 + 2 j zeta w W).
    """
    f = grid.force()
    rows = []
    for w, z in zip(np.atleast_1d(wn), np.atleast_1d(zeta)):
        wd = w * np.sqrt(max(1 - z * z, 1e-12))
        lp, lm = complex(-z * w, wd), complex(-z * w, -wd)
        # 1 / ((s - lp)(s - lm)) = (1 / (lp - lm)) (1/(s - lp) - 1/(s - lm))
        q = (first_order(lp, f, grid.h) - first_order(lm, f, grid.h)) / (lp - lm)
        rows += [q.real, -q.imag]
    return per_rev_1x(grid, np.array(rows))
