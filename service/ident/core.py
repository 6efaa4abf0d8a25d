"""`identify_window`: one window of C channels in, one :class:`ChannelEstimate` per channel out.

The per-window entry point of the worker and of the edge-side identifier. It screens the window
(non-finite samples, flat line, too short), adds it to the channels' exponentially weighted
sufficient statistics (:mod:`service.ident.rls`), solves AR(p) or ARX(p, K), chooses the order
when asked (:mod:`service.ident.order`), turns coefficients into poles with covariance
(:mod:`service.ident.poles`) and tracks them across windows (:mod:`service.ident.tracking`).
The types are in :mod:`.config`, the steps shared with :mod:`.many` in :mod:`.steps` and
:mod:`.estimates`, the solve in :mod:`.solve`; a channel that is not ok says why in
``ChannelEstimate.failure`` (:class:`~service.ident.failures.Failure`).

Reported poles: the complex poles with ``Im z > 0`` of a real channel (one per conjugate pair;
each pair is one vibration mode). Real poles are not modes (no oscillation: a drift, a DC offset,
coloured noise); they are kept in ``ChannelEstimate.real_poles`` for inspection, never in ``poles``.
For a complex channel (``x + j y``) every complex pole is reported: ``Im z > 0`` is forward whirl,
``Im z < 0`` backward whirl (``f_hz`` stays ``|s| / 2 pi >= 0``).
"""
from __future__ import annotations

import numpy as np

from service.ident import poles as pm
from service.ident.config import ChannelEstimate, IdentConfig, IdentState, WindowArrays
from service.ident.estimates import Columns, estimates
from service.ident.failures import Failure
from service.ident.solve import solve_with_ridge
from service.ident.steps import begin, pole_arrays, update_window

__all__ = ["IdentConfig", "ChannelEstimate", "identify_window", "identify_arrays", "WindowArrays", "IdentState",
           "Failure"]


def identify_arrays(y: np.ndarray, fs: float, *, angle: np.ndarray | None = None,
                    config: IdentConfig = IdentConfig(), state: IdentState | None = None,
                    transient_start: bool = False, contiguous: bool = True, restart: bool = False
                    ) -> tuple[WindowArrays, IdentState]:
    """:func:`identify_window` without building Pole objects or tracking modes: the vectorised
    core (statistics update, solve, roots, covariances) for throughput-bound callers."""
    y, angle, st = begin(y, fs, angle, config, state, transient_start, contiguous, restart)
    cfg = config
    C = st.channels
    n_exo = st.ewls.n_exo
    is_complex = st.complex_
    failures, good, speed = update_window(y, fs, angle, cfg, st, contiguous, restart)

    # lagged harmonic regressors are collinear at constant speed: a tiny ridge on that block
    ridge = 1e-9 if (cfg.harmonic_lags and cfg.harmonics) else 0.0
    if cfg.order == "auto":
        from service.ident.order import select_order

        orders, _ = select_order(st.ewls, cfg.criterion, max_order=cfg.max_order, exo_ridge=ridge)
    else:
        orders = np.full(C, int(cfg.order))
    r = int(orders.max()) if C else 0
    n_par = r + n_exo
    res = WindowArrays(
        ok=np.zeros(C, bool), reason=[f.message if f else None for f in failures], failure=failures,
        order=orders.astype(int),
        z=np.full((C, r), np.nan + 0j), cov_z=np.full((C, r, 2, 2), np.nan),
        f_hz=np.full((C, r), np.nan), zeta=np.full((C, r), np.nan),
        cov_fz=np.full((C, r, 2, 2), np.nan), report=np.zeros((C, r), bool),
        theta=np.full((C, n_par), np.nan, dtype=y.dtype), cov_theta=np.full((C, n_par, n_par), np.nan, dtype=y.dtype),
        sigma2=np.full(C, np.nan), speed_rpm=speed,
    )
    single = cfg.order != "auto"
    for q in np.unique(orders):
        q = int(q)
        sel = np.flatnonzero(orders == q) if not single else slice(None)
        sol = solve_with_ridge(st.ewls, q, ridge)
        okq = sol.ok[sel] & good[sel]
        z, cz, f, zeta, cfz = pole_arrays(sol.theta[sel], sol.cov[sel], okq, q, fs)
        res.z[sel, :q], res.cov_z[sel, :q], res.f_hz[sel, :q], res.zeta[sel, :q] = z, cz, f, zeta
        res.cov_fz[sel, :q] = cfz
        res.report[sel, :q] = ((z.imag != 0) if is_complex else (z.imag > 0)) & okq[:, None]
        if single:   # one order for all channels: the solution arrays are the result
            res.theta, res.cov_theta, res.sigma2 = sol.theta, sol.cov, sol.sigma2
        else:
            ix = np.r_[np.arange(q), np.arange(r, r + n_exo)].astype(int)
            res.theta[np.ix_(sel, ix)] = sol.theta[sel]
            res.cov_theta[np.ix_(sel, ix, ix)] = sol.cov[sel]
            res.sigma2[sel] = sol.sigma2[sel]
        res.ok[sel] = okq
        if cfg.order == "auto":
            if res.stable is None:
                res.stable = np.zeros((C, r), bool)
            res.stable[sel, :q] = _stability(st.ewls, sel, q, z, fs, ridge=ridge)
        for c in np.flatnonzero(good & ~sol.ok):
            if single or orders[c] == q:
                res.reason[c] = sol.reason[c]
                res.failure[c] = sol.failure[c]
    return res, st


def _stability(ew, sel, q, z, fs, need=2, ridge=0.0):
    """Stabilisation check for the chosen order q: which of its roots reappear at orders q+1 and
    q+2 of the same statistics (1 % in f, 5 % in zeta; :func:`service.ident.order.stable_poles`).
    A physical pole survives over-ordering; a noise pole moves. Orders above the state's maximum
    are not available: then only those that are (none: all False)."""
    from service.ident.order import stable_poles

    higher = []
    for qq in range(q + 1, min(q + need, ew.p) + 1):
        sol = solve_with_ridge(ew, qq, ridge)
        phi = np.where(np.isfinite(sol.theta[sel, :qq]), sol.theta[sel, :qq], 0)
        higher.append(pm.ar_roots(phi))
    out = np.zeros(z.shape, bool)
    if not higher:
        return out
    for i in range(len(sel)):
        seq = [h[i] for h in reversed(higher)] + [z[i]]
        out[i] = stable_poles(seq, fs, need=len(higher))[-1]
    return out


def identify_window(y: np.ndarray, fs: float, *, angle: np.ndarray | None = None,
                    config: IdentConfig = IdentConfig(), state: IdentState | None = None,
                    transient_start: bool = False, contiguous: bool = True, restart: bool = False,
                    ) -> tuple[list[ChannelEstimate], IdentState]:
    """Identify one window of C channels.

    y: (C, N) displacement [m] of C real channels (a complex array is the whirl signal x + j y);
    angle: (N,) shaft angle [rad] or None (then no harmonic regressors: plain AR);
    config: the estimator; state: what the previous call for the same channels returned (None on
    the first window); transient_start: this window begins a new startup/coastdown, and with
    ``config.reset_on_transient`` the statistics are cleared first; contiguous: False when samples
    were skipped since the previous window (the lag history is then not carried over); restart:
    discard the accumulated statistics but keep the mode tracks (independent windows, stable ids).

    With forgetting = 1 a carried state keeps everything since the first window (a cumulative
    estimate); pass ``state=None`` for independent windows, or use forgetting < 1 to track.

    Returns one ChannelEstimate per channel and the new opaque state to pass with the next window.
    A bad channel gives ok=False with a reason; it never raises for the other channels. Raises
    ValueError only for malformed arguments (y not 2-D, angle of the wrong length, fs <= 0, a state
    object that no identify_window call made). A state of another channel count, fs or configuration
    is not continued: the window starts a fresh state.
    """
    res, st = identify_arrays(y, fs, angle=angle, config=config, state=state,
                              transient_start=transient_start, contiguous=contiguous, restart=restart)
    cols = Columns(res.ok, res.reason, res.failure, res.order, res.report, res.z, res.cov_z, res.f_hz, res.zeta,
                    res.cov_fz, res.sigma2, res.theta, res.stable, st.complex_)
    return estimates(cols, 0, st, config, res.speed_rpm), st
