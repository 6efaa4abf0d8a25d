"""Modal fit of a measured 1X Bode: natural frequencies and damping ratios with confidence.

Model of the complex 1X response to unbalance at one probe (rational fraction, one term per mode):

    H(W) = c0 + c2 W^2 + sum_k a_k W^2 / (w_k^2 - W^2 + 2 j zeta_k w_k W)

W running speed [rad/s]; c0 complex slow-roll runout [m]; c2 W^2 the residual of the modes above
the fitted range; a_k complex modal residues (unbalance times mode shape) [m]; w_k [rad/s] and
zeta_k the poles, s_k = -zeta_k w_k +- j w_k sqrt(1 - zeta_k^2).

Fit: nonlinear least squares on the real and imaginary residuals (scipy.optimize.least_squares),
the linear parameters (c0, c2, a_k) first solved by linear least squares for each trial pole set
(variable projection) to start the joint fit. Confidence: the Gauss-Newton covariance
s^2 (J^T J)^-1 with s^2 = RSS / (2 n - p), inflated by (1 + rho) / (1 - rho) where rho is the lag-1
autocorrelation of the residuals along speed (correlated residuals carry less information than
their number says); intervals are symmetric on log w and log zeta. The number of modes is chosen
by BIC = 2 n log(RSS / 2 n) + p log(2 n) among 1..max_modes.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import optimize, stats

from service.diagnosis.bode.sweep import SweepGrid, oscillator_1x

__all__ = ["ModalFit", "Mode", "bin_bode", "fit_modes", "frf", "select_modes"]


@dataclass
class Mode:
    f_hz: float  # undamped natural frequency w_k / 2 pi [Hz]
    zeta: float  # damping ratio [-]
    f_ci_hz: tuple[float, float]
    zeta_ci: tuple[float, float]
    f_sd_hz: float
    zeta_sd: float
    residue: complex  # a_k [same unit as H]

    @property
    def rpm(self) -> float:
        return self.f_hz * 60.0

    @property
    def peak(self) -> float:
        """|a_k| / (2 zeta_k): the mode's resonant amplitude [unit of H]."""
        return abs(self.residue) / (2 * self.zeta)

    def to_dict(self) -> dict:
        return {"f_hz": self.f_hz, "peak": self.peak, "rpm": self.rpm, "zeta": self.zeta, "f_ci_hz": list(self.f_ci_hz),
                "rpm_ci": [self.f_ci_hz[0] * 60, self.f_ci_hz[1] * 60], "zeta_ci": list(self.zeta_ci),
                "f_sd_hz": self.f_sd_hz, "zeta_sd": self.zeta_sd,
                "residue": {"re": self.residue.real, "im": self.residue.imag}}


@dataclass
class ModalFit:
    modes: list[Mode]
    c0: complex
    c2: complex
    level: float  # confidence level of the intervals
    rms: float  # RMS of |H - H_fit| [unit of H]
    n: int  # number of complex points
    inflation: float  # variance inflation for correlated residuals (1: none)
    bic: float
    params: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    sweep: tuple | None = field(repr=False, default=None)

    def predict(self, omega, steady: bool = False) -> np.ndarray:
        """The fitted H at omega [rad/s]: along the fitted sweep (same points) or, with
        ``steady``, the steady-state response of the same poles and residues."""
        return frf(omega, self.params, None if steady else self.sweep)

    def to_dict(self) -> dict:
        return {"modes": [m.to_dict() for m in self.modes], "level": self.level, "rms": self.rms, "n": self.n,
                "variance_inflation": self.inflation, "bic": self.bic,
                "runout": {"re": self.c0.real, "im": self.c0.imag}}


def _unpack(p: np.ndarray):
    """p = [log w_k, log zeta_k, Re c0, Im c0, Re c2, Im c2, Re a_k, Im a_k]."""
    k = (len(p) - 4) // 4
    wn = np.exp(p[:k])
    zeta = np.exp(p[k:2 * k])
    lin = p[2 * k:]
    return wn, zeta, lin


def _basis(omega: np.ndarray, wn: np.ndarray, zeta: np.ndarray, sweep=None) -> np.ndarray:
    """Complex columns multiplied by the real linear parameters: 1, j, (W/w_1)^2, j (W/w_1)^2,
    then per mode the responses to a real and an imaginary unit residue (steady-state fraction,
    or the per-revolution 1X along ``sweep``, :func:`service.diagnosis.bode.sweep.oscillator_1x`)."""
    W = omega[:, None]
    r2 = (omega / wn[0]) ** 2
    cols = [np.ones_like(omega) + 0j, 1j * np.ones_like(omega), r2 + 0j, 1j * r2]
    if sweep is None:
        modal = W**2 / (wn**2 - W**2 + 2j * zeta * wn * W)
        for k in range(len(wn)):
            cols += [modal[:, k], 1j * modal[:, k]]
    else:
        grid, rows = sweep
        B = oscillator_1x(grid, wn, zeta)[:, rows]
        cols += list(B)
    return np.column_stack(cols)


def _complex_coefs(lin: np.ndarray):
    c0 = lin[0] + 1j * lin[1]
    c2 = lin[2] + 1j * lin[3]
    a = lin[4::2] + 1j * lin[5::2]
    return c0, c2, a


def frf(omega, params: np.ndarray, sweep=None) -> np.ndarray:
    """H(W) of the module docstring for the packed parameters of a :class:`ModalFit` (W in rad/s);
    with ``sweep`` = (SweepGrid, row indices) the per-revolution 1X along the measured sweep."""
    omega = np.asarray(omega, float)
    wn, zeta, lin = _unpack(params)
    return _basis(omega, wn, zeta, sweep) @ lin


def _linear(omega, H, wn, zeta, sweep=None):
    B = _basis(omega, wn, zeta, sweep)
    A = np.vstack([B.real, B.imag])
    coef, *_ = np.linalg.lstsq(A, np.concatenate([H.real, H.imag]), rcond=None)
    return coef, H - B @ coef


def _pack(wn, zeta, coef) -> np.ndarray:
    return np.concatenate([np.log(wn), np.log(zeta), coef])


def _peaks(omega: np.ndarray, H: np.ndarray, n: int) -> list[float]:
    """The n highest local maxima of |H| (lightly smoothed) as starting frequencies [rad/s]."""
    amp = np.abs(H)
    if amp.size >= 5:
        amp = np.convolve(amp, np.ones(3) / 3, mode="same")
    idx = [i for i in range(1, amp.size - 1) if amp[i] >= amp[i - 1] and amp[i] >= amp[i + 1]]
    idx = sorted(idx, key=lambda i: -amp[i])[:n]
    return sorted(float(omega[i]) for i in idx)


def fit_modes(omega, H, n_modes: int, *, level: float = 0.95, start: list[float] | None = None,
              zeta0: float = 0.02, sweep: SweepGrid | None = None, rows=None) -> ModalFit:
    """Fit ``n_modes`` modes to the complex 1X response H [any unit] at speeds omega [rad/s].

    start: starting natural frequencies [rad/s] (default: the highest peaks of |H|).
    sweep, rows: fit the per-revolution 1X along a measured sweep instead of the steady-state
    response (H[i] is revolution rows[i] of ``sweep``; see :mod:`service.diagnosis.bode.sweep`).
    Returns a :class:`ModalFit` with per-mode f [Hz], zeta and their ``level`` confidence intervals.
    """
    omega = np.asarray(omega, float)
    H = np.asarray(H, complex)
    if omega.shape != H.shape or omega.ndim != 1:
        raise ValueError("omega and H must be 1-D arrays of one length")
    if omega.size < 4 * n_modes + 6:
        raise ValueError(f"{omega.size} points cannot support a {n_modes}-mode fit")
    if not 0 < level < 1:
        raise ValueError("level must lie in (0, 1)")
    sw = None
    if sweep is not None:
        rows = np.arange(omega.size) if rows is None else np.asarray(rows, int)
        if rows.shape != omega.shape:
            raise ValueError("rows must give one sweep revolution per point")
        sw = (sweep, rows)
    else:
        o = np.argsort(omega)
        omega, H = omega[o], H[o]
    w0 = list(start) if start is not None else _peaks(omega, H, n_modes)
    span = omega[-1] - omega[0]
    while len(w0) < n_modes:  # fewer peaks than modes: spread the rest over the range
        w0.append(omega[0] + span * (len(w0) + 1) / (n_modes + 1))
    # variable projection over a small grid around each start, then the joint fit
    best = None
    for scale in (0.99, 1.0, 1.01):
        for z in (zeta0 / 2, zeta0, 2 * zeta0):
            wn = np.sort(np.asarray(w0[:n_modes], float)) * scale
            zt = np.full(n_modes, z)
            coef, r = _linear(omega, H, wn, zt, sw)
            rss = float(np.sum(np.abs(r) ** 2))
            if best is None or rss < best[0]:
                best = (rss, wn, zt, coef)
    _, wn, zt, coef = best
    p0 = _pack(wn, zt, coef)
    scale_h = float(np.max(np.abs(H))) or 1.0

    def resid(p):
        r = (H - frf(omega, p, sw)) / scale_h
        return np.concatenate([r.real, r.imag])

    sol = optimize.least_squares(resid, p0, method="lm", x_scale="jac", max_nfev=4000)
    p = sol.x
    r = resid(p)
    m = r.size
    npar = p.size
    rss = float(np.sum(r**2))
    s2 = rss / max(m - npar, 1)
    J = sol.jac
    try:
        cov = s2 * np.linalg.pinv(J.T @ J)
    except np.linalg.LinAlgError:
        cov = np.full((npar, npar), np.nan)
    rc = H - frf(omega, p, sw)
    rho = 0.0
    if rc.size > 3:
        num = np.sum((rc[1:] * np.conj(rc[:-1])).real)
        den = np.sum(np.abs(rc) ** 2)
        rho = float(np.clip(num / den, 0.0, 0.95)) if den > 0 else 0.0
    infl = (1 + rho) / (1 - rho)
    cov = cov * infl
    zq = stats.norm.ppf(0.5 + level / 2)
    wn, zeta, lin = _unpack(p)
    c0, c2, a = _complex_coefs(lin)
    k = n_modes
    modes = []
    for i in np.argsort(wn):
        sl, sz = np.sqrt(max(cov[i, i], 0.0)), np.sqrt(max(cov[k + i, k + i], 0.0))
        f = wn[i] / (2 * np.pi)
        modes.append(Mode(f_hz=float(f), zeta=float(zeta[i]),
                          f_ci_hz=(float(f * np.exp(-zq * sl)), float(f * np.exp(zq * sl))),
                          zeta_ci=(float(zeta[i] * np.exp(-zq * sz)), float(zeta[i] * np.exp(zq * sz))),
                          f_sd_hz=float(f * sl), zeta_sd=float(zeta[i] * sz), residue=complex(a[i])))
    n = omega.size
    bic = 2 * n * np.log(max(rss, 1e-300) / (2 * n)) + npar * np.log(2 * n)
    return ModalFit(modes=modes, c0=complex(c0), c2=complex(c2), level=level,
                    rms=float(np.sqrt(np.mean(np.abs(rc) ** 2))), n=n, inflation=float(infl), bic=float(bic), params=p,
                    sweep=sw)


def select_modes(omega, H, max_modes: int = 3, *, level: float = 0.95, sweep: SweepGrid | None = None,
                 rows=None) -> tuple[ModalFit, list[ModalFit]]:
    """Fits with 1..max_modes modes; the one with the lowest BIC (and every fit, for the report)."""
    fits = []
    for k in range(1, max_modes + 1):
        try:
            fits.append(fit_modes(omega, H, k, level=level, sweep=sweep, rows=rows))
        except (ValueError, np.linalg.LinAlgError):
            continue
    if not fits:
        raise ValueError("no modal fit converged")
    lo, hi = np.min(omega) / (2 * np.pi), np.max(omega) / (2 * np.pi)
    # a pole outside the measured range or overdamped only mimics the background: not a mode
    ok = [f for f in fits if all(m.zeta < 0.5 and lo <= m.f_hz <= hi for m in f.modes)] or fits
    return min(ok, key=lambda f: f.bic), fits


def bin_bode(rpm, H, width_rpm: float = 10.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Complex mean of H in speed bins of ``width_rpm``: (rpm centre of mass, H mean, count).

    A dwell (thousands of revolutions at one speed) then counts as one point, like one revolution
    of the sweep: the fit is not dominated by the speeds where the rotor happened to stay."""
    rpm = np.asarray(rpm, float)
    H = np.asarray(H, complex)
    ok = np.isfinite(rpm) & np.isfinite(H)
    rpm, H = rpm[ok], H[ok]
    b = np.floor(rpm / width_rpm).astype(int)
    _, inv, cnt = np.unique(b, return_inverse=True, return_counts=True)
    r = np.bincount(inv, rpm) / cnt
    hr = np.bincount(inv, H.real) / cnt
    hi = np.bincount(inv, H.imag) / cnt
    return r, hr + 1j * hi, cnt
