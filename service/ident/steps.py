"""The steps of :func:`service.ident.identify_window` that :func:`service.ident.many.identify_many`
shares: checking the arguments and choosing the state to continue (:func:`begin`), screening the
window (:func:`screen`), the exogenous regressors (:func:`regressors`), the statistics update
(:func:`update_window`) and the poles of solved coefficients (:func:`pole_arrays`).
"""
from __future__ import annotations

import numpy as np

from service.ident import poles as pm
from service.ident import rls
from service.ident.config import IdentConfig, IdentState
from service.ident.failures import Failure
from service.ident.tracking import ModeTracker

__all__ = ["new_state", "screen", "rotating", "speed_rpm", "begin", "regressors", "screener", "mark_overflowed",
           "update_window", "pole_arrays"]


def new_state(config: IdentConfig, fs: float, C: int, is_complex: bool) -> IdentState:
    """A fresh state for C channels (real or complex) of this configuration and sample rate."""
    n_exo = int(config.intercept) + 2 * config.harmonics * (config.harmonic_lags + 1)
    st = rls.new_state(C, config.lags, n_exo, config.forgetting,
                       dtype=np.complex128 if is_complex else np.float64)
    return IdentState(config=config, fs=fs, channels=C, complex_=is_complex, ewls=st,
                      trackers=[ModeTracker() for _ in range(C)])


def screen(y: np.ndarray, finite=None, span=None, scale=None) -> tuple[np.ndarray, list]:
    """Per-channel window checks: (good mask, failures). Not good: any non-finite sample
    (:attr:`Failure.non_finite`), or a flat line (no sample departs from the first by more than
    1e-12 of the largest magnitude, :attr:`Failure.flat_line`). finite/span/scale may come
    precomputed from the fused kernel."""
    C, N = y.shape
    failures: list = [None] * C
    if finite is None:
        finite = np.isfinite(y).all(axis=1)
        with np.errstate(invalid="ignore", over="ignore"):
            yz = np.where(np.isfinite(y), y, 0)
            span = np.abs(yz - yz[:, :1]).max(axis=1) if N else np.zeros(C)
            scale = np.abs(yz).max(axis=1) if N else np.zeros(C)
    flat = finite & ~(span > 1e-12 * np.maximum(scale, 1e-300))
    for c in np.flatnonzero(~finite | flat).tolist():
        failures[c] = Failure.non_finite if not finite[c] else Failure.flat_line
    return finite & ~flat, failures


def rotating(angle: np.ndarray) -> bool:
    """True when the angle advances by at least a quarter turn over the window."""
    idx = np.flatnonzero(np.isfinite(angle))
    if idx.size < 2:
        return False
    ua = np.unwrap(angle[idx])
    return bool(abs(ua[-1] - ua[0]) >= np.pi / 2)


def speed_rpm(angle: np.ndarray | None, fs: float) -> float:
    """Mean speed [rpm] over the window; the angle may be cumulative or wrapped to 2 pi."""
    if angle is None:
        return float("nan")
    a = np.asarray(angle, float)
    idx = np.flatnonzero(np.isfinite(a))
    if idx.size < 2:
        return float("nan")
    ua = np.unwrap(a[idx])
    return float((ua[-1] - ua[0]) / ((idx[-1] - idx[0]) / fs) / (2 * np.pi) * 60.0)


def begin(y, fs, angle, config, state, transient_start=False, contiguous=True, restart=False):
    """The checked window ``y (C, N)`` (float64 or complex128), angle (float or None) and the state
    it continues (a fresh one when ``state`` is None or belongs to another channel set or
    configuration), with the resets that transient_start / restart / contiguous ask for.
    Raises ValueError for malformed arguments."""
    y = np.asarray(y)
    if y.ndim == 1:
        y = y[None, :]
    if y.ndim != 2:
        raise ValueError(f"y must be (channels, samples), got shape {y.shape}")
    if not (np.isfinite(fs) and fs > 0):
        raise ValueError(f"fs must be a positive number, got {fs}")
    C, N = y.shape
    is_complex = np.iscomplexobj(y)
    y = y.astype(np.complex128 if is_complex else np.float64, copy=False)
    if angle is not None:
        angle = np.asarray(angle, float)
        if angle.shape != (N,):
            raise ValueError(f"angle must have shape ({N},), got {angle.shape}")
    if state is not None and not isinstance(state, IdentState):
        raise ValueError("state must be the object returned by a previous identify_window call")
    if state is None or not state.matches(config, fs, C, is_complex):
        # a state of another channel set / configuration cannot continue: start afresh (a worker
        # whose point changed its channel list must not fail on it)
        st = new_state(config, fs, C, is_complex)
    else:
        st = state
    if transient_start and config.reset_on_transient:
        rls.reset_channels(st.ewls, np.ones(C, bool))
        for tr in st.trackers:
            tr.reset()
    if restart:
        rls.reset_channels(st.ewls, np.ones(C, bool))
    if not contiguous:
        st.ewls.tail_ok[:] = False
    return y, angle, st


def regressors(angle, N, fs, cfg, st, contiguous=True, restart=False):
    """(speed [rpm], exogenous regressors x (N, E), rows to use or None) of one window; keeps the
    state's angle tail (lagged harmonic regressors)."""
    speed = speed_rpm(angle, fs)
    if angle is not None and not rotating(angle):
        angle = None   # a stopped shaft (the edge sends angle 0): no harmonic regressors this window
    row_ok = None
    L = cfg.harmonic_lags
    if cfg.harmonics > 0 and angle is not None:
        before = st.angle_tail if (L and contiguous and not restart and st.angle_tail is not None) else None
        if L:
            head_ok = np.isfinite(before) if before is not None else np.full(L, bool(np.isfinite(angle[:1]).all()))
            ext_ok = np.concatenate([head_ok, np.isfinite(angle)])
            a_ok = np.ones(N, bool)
            for j in range(L + 1):   # row t needs angle_{t-j} for every lag j
                a_ok &= ext_ok[L - j:L - j + N]
        else:
            a_ok = np.isfinite(angle)
        row_ok = a_ok if not a_ok.all() else None
        x = rls.exogenous(np.where(np.isfinite(angle), angle, 0.0), N, cfg.harmonics, cfg.intercept,
                          lags=L, angle_before=None if before is None else np.where(np.isfinite(before), before, 0.0))
        x = np.where(np.isfinite(x), x, 0.0)
        if L:
            prev = before if before is not None else np.full(L, np.nan)
            st.angle_tail = np.concatenate([prev, angle])[-L:]
    else:
        st.angle_tail = None
        # no angle: harmonic columns are zero in this window; they stay identifiable only through
        # earlier windows of the state, otherwise solve() leaves them out (plain AR)
        x = np.zeros((N, st.ewls.n_exo))
        if cfg.intercept:
            x[:, 0] = 1.0
    return speed, x, row_ok


def screener(y, failures):
    """The ``screen`` callback of :func:`service.ident.rls.update`: :func:`screen`, its failures
    written into ``failures``."""
    def check(fin, span, scale):
        g, f = screen(y, fin, span, scale)
        failures[:] = f
        return g
    return check


def mark_overflowed(failures, good) -> None:
    """Channels the update refused without a screening failure overflowed (their state was reset)."""
    for c in np.flatnonzero(~good):
        if failures[c] is None:
            failures[c] = Failure.overflow


def update_window(y, fs, angle, cfg, st, contiguous=True, restart=False):
    """Add the window to the state's statistics: (failures, updated channels, speed [rpm])."""
    failures: list = [None] * st.channels
    speed, x, row_ok = regressors(angle, y.shape[1], fs, cfg, st, contiguous, restart)
    good = rls.update(st.ewls, y, x, row_ok=row_ok, screen=screener(y, failures))
    mark_overflowed(failures, good)
    st.windows += 1
    return failures, good, speed


def pole_arrays(theta, cov, okq, q, fs):
    """AR roots ``z (C, q)``, their covariance ``(C, q, 2, 2)``, f [Hz], zeta and the (f, zeta)
    covariance from the solved coefficients ``theta (C, n)`` / ``cov (C, n, n)`` of the channels
    ``okq`` (the others nan)."""
    phi = np.where(okq[:, None], theta[:, :q], 0)
    cphi = np.where(okq[:, None, None], cov[:, :q, :q], 0)
    z = pm.ar_roots(phi)
    cz = pm.root_covariance(z, phi, cphi)
    f, zeta = pm.z_to_fzeta(z, fs)
    cfz = pm.fzeta_covariance(z, cz, fs)
    nanc = ~okq
    z[nanc] = np.nan
    for a in (cz, f, zeta, cfz):
        a[nanc] = np.nan
    return z, cz, f, zeta, cfz
