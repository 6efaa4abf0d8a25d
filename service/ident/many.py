"""Identification of many windows at once (the worker's drained batch): :func:`identify_many`.

``identify_window`` pays ~0.4 ms of numpy and numba call overhead per window whatever the channel
count. Here the windows of one call that share a sample rate, channel count and length are one
stack: their states' statistics are gathered into one array, every window's samples are added to
its own channels in one compiled pass (:func:`service.ident.rls.update_stacked`: each window has its
own shaft angle, hence its own exogenous regressors), the speeds come from one vectorised phase
unwrap, and the solve, roots and covariances run once over all channels. Only the mode tracking
and the Pole objects stay per window (the same code as identify_window's, :func:`service.ident.estimates.estimates`).

Results are those of ``identify_window(y, fs, angle=angle, config=config, state=state)`` window by
window, the same numbers, not just close ones: every channel's sums are formed from the same
products in the same order (the tests hold them equal bit for bit). Windows whose angle has unknown
(non-finite) samples, or that are shorter than 2 samples, take the per-window statistics update
and join the stacked solve; configurations the stacked path does not cover (order "auto", lagged
harmonic regressors, complex channels) go through ``identify_window`` unchanged.
The states passed in one call must be distinct objects (they are updated in place): a caller with
several windows of one point splits them into successive calls, as the worker does. After the
call a state's small per-channel vectors (weight sums, lag tail) are views into that call's stack
(a few hundred bytes per window pinned until the state's next window); its Gram matrices are its own.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from service.ident import rls
from service.ident.config import ChannelEstimate, IdentConfig, IdentState
from service.ident.core import identify_window
from service.ident.estimates import Columns, estimates
from service.ident.solve import Solution, solve
from service.ident.steps import begin, mark_overflowed, pole_arrays, screener, update_window

__all__ = ["identify_many", "stackable"]

_FIELDS = ("R", "R2", "sw", "sw2", "rows", "tail", "tail_ok")


def stackable(config: IdentConfig) -> bool:
    """True when :func:`identify_many` solves windows of this configuration stacked."""
    return config.order != "auto" and config.harmonic_lags == 0


def identify_many(windows: Sequence[tuple[np.ndarray, float, np.ndarray | None, IdentState | None]],
                  config: IdentConfig) -> list[tuple[list[ChannelEstimate], IdentState]]:
    """``[(y, fs, angle, state), ...]`` -> ``[(estimates, new_state), ...]`` as identify_window.

    y: (C, N) real displacement [m]; fs [Hz]; angle: (N,) shaft angle [rad] or None; state: the
    previous state of that window's channel set, or None. Raises ValueError for malformed
    arguments as identify_window does, and for a state object passed twice; the windows of the
    stacked path are all checked before any state is touched.
    """
    out: list = [None] * len(windows)
    seen: set[int] = set()
    for _, _, _, s in windows:
        if s is not None:
            if id(s) in seen:
                raise ValueError("identify_many: one state object passed for two windows")
            seen.add(id(s))
    groups: dict[tuple, list] = {}
    direct = []
    ok_config = stackable(config)
    for i, (y, fs, angle, state) in enumerate(windows):
        y = np.asarray(y)
        if not ok_config or np.iscomplexobj(y) or y.ndim != 2 or y.shape[0] == 0:
            direct.append(i)
            continue
        y, angle, st = begin(y, fs, angle, config, state)
        groups.setdefault((fs, y.shape), []).append((i, y, angle, st))
    for i in direct:
        y, fs, angle, state = windows[i]
        out[i] = identify_window(y, fs, angle=angle, config=config, state=state)
    for (fs, _), group in groups.items():
        for i, res in _identify_group(group, fs, config):
            out[i] = res
    return out


def _identify_group(group, fs, cfg):
    """(index, (estimates, state)) for windows of one sample rate and shape."""
    C, N = group[0][1].shape
    stacked, single = [], []   # single: non-finite angle samples or too short: per-window update
    for t in group:
        angle = t[2]
        if N < 2 or (angle is not None and not np.isfinite(angle).all()):
            single.append(t)
        else:
            stacked.append(t)
    order, failures, good, speed = [], [], [], []
    ew = None
    if stacked:
        ew, r, g, sp = _update_stacked(stacked, fs, cfg)
        order += stacked
        failures += r
        good.append(g)
        speed += sp
    for t in single:
        r, g, sp = update_window(t[1], fs, t[2], cfg, t[3])
        order.append(t)
        failures += r
        good.append(g)
        speed.append(sp)
    if single:
        ew = _gather([t[3] for t in order])
    return _solve(order, ew, np.concatenate(good), failures, speed, fs, cfg)


def _gather(states) -> rls.EwlsState:
    e0 = states[0].ewls
    arrs = {f: (None if getattr(e0, f) is None else np.concatenate([getattr(s.ewls, f) for s in states]))
            for f in _FIELDS}
    return rls.EwlsState(p=e0.p, n_exo=e0.n_exo, lam=e0.lam, **arrs)


def _update_stacked(group, fs, cfg):
    """The statistics update of :func:`service.ident.steps.update_window` for windows with finite angles (or
    none), all in one :func:`rls.update_stacked` call; the states' arrays become views of the
    stack. Returns the stacked statistics, per channel the failures and the updated mask, and per
    window the speed [rpm]."""
    W = len(group)
    C, N = group[0][1].shape
    sts = [t[3] for t in group]
    ew = _gather(sts)
    E = ew.n_exo
    speed = np.full(W, np.nan)
    xt = np.zeros((N, E, W))
    if cfg.intercept:
        xt[:, 0, :] = 1.0
    with_angle = [k for k, t in enumerate(group) if t[2] is not None]
    rotating = []
    if with_angle:
        A = np.stack([group[k][2] for k in with_angle])
        sp, turning = _speed_rpm_many(A, fs)
        speed[with_angle] = sp
        rotating = [k for k, r in zip(with_angle, turning.tolist()) if r]
    if cfg.harmonics > 0 and rotating:
        if len(rotating) < len(with_angle):
            A = A[turning]
        at = rotating if len(rotating) < W else slice(None)
        # the columns of rls.exogenous, elementwise alike; k * angle overflows (then cos is nan,
        # which steps.regressors sets to 0) only for |angle| > 1e307
        big = not np.abs(A).max() < 1e300
        col = int(cfg.intercept)
        for h in range(1, cfg.harmonics + 1):
            hA = h * A
            for fn in (np.cos, np.sin):
                v = fn(hA)
                xt[:, col, at] = np.where(np.isfinite(v), v, 0.0).T if big else v.T
                col += 1
    for k in set(range(W)) - set(rotating if cfg.harmonics > 0 else ()):
        sts[k].angle_tail = None   # as steps.regressors: no harmonic regressors this window
    y = np.stack([t[1] for t in group]).reshape(W * C, N)
    failures: list = [None] * (W * C)
    good = rls.update_stacked(ew, y, xt, C, screen=screener(y, failures))
    mark_overflowed(failures, good)
    for k, st in enumerate(sts):
        st.windows += 1
        e = st.ewls
        s = slice(k * C, (k + 1) * C)
        # the Gram matrices are copied out (a point that stops sending must not pin its batch's
        # stack); the small per-channel vectors stay views of the stack's
        e.R = ew.R[s].copy()
        e.R2 = ew.R2[s].copy() if ew.R2 is not None else None
        e.sw, e.sw2, e.rows, e.tail, e.tail_ok = ew.sw[s], ew.sw2[s], ew.rows[s], ew.tail[s], ew.tail_ok[s]
    return ew, failures, good, speed.tolist()


def _speed_rpm_many(A: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`service.ident.steps.speed_rpm` and :func:`~service.ident.steps.rotating` of the finite angles ``A (W, N)`` [rad],
    window by window, the same numbers (the unwrapped turn as np.unwrap forms it, compiled)."""
    from service.ident._kernels import unwrapped_turn

    turn = unwrapped_turn(A)
    N = A.shape[1]
    return turn / ((N - 1) / fs) / (2 * np.pi) * 60.0, np.abs(turn) >= np.pi / 2


def _solve_split(ew: rls.EwlsState, q: int, C: int) -> Solution:
    """solve of the stack, in two parts when only some windows have exogenous columns that
    were never excited (no angle seen yet): solve treats a batch with such columns on another
    code path (numpy then sums in another order), so each part is solved as its windows would be
    alone, and a channel's numbers never depend on the other windows of the call."""
    W = ew.channels // C
    p, E = ew.p, ew.n_exo
    exo = np.arange(p, p + E)
    dead = (ew.R[:, exo, exo] == 0).reshape(W, C * E).any(axis=1) if E else np.zeros(W, bool)
    if dead.all() or not dead.any():
        return solve(ew, order=q)
    sol = None
    for part in (~dead, dead):
        idx = np.flatnonzero(np.repeat(part, C))
        sub = solve(rls.EwlsState(p=p, n_exo=E, lam=ew.lam, **{f: None if getattr(ew, f) is None else getattr(ew, f)[idx]
                                                                  for f in _FIELDS}), order=q)
        if sol is None:
            G = ew.channels
            sol = Solution(theta=np.empty((G,) + sub.theta.shape[1:], sub.theta.dtype),
                               cov=np.empty((G,) + sub.cov.shape[1:], sub.cov.dtype), sigma2=np.empty(G),
                           dof=np.empty(G), ok=np.empty(G, bool), reason=[None] * G, failure=[None] * G)
        for name in ("theta", "cov", "sigma2", "dof", "ok"):
            getattr(sol, name)[idx] = getattr(sub, name)
        for c, r, f in zip(idx.tolist(), sub.reason, sub.failure):
            sol.reason[c] = r
            sol.failure[c] = f
    return sol


def _solve(order, ew, good, failures, speed, fs, cfg):
    q = int(cfg.order)
    sol = _solve_split(ew, q, order[0][3].channels)
    okq = sol.ok & good
    z, cz, f, zeta, cfz = pole_arrays(sol.theta, sol.cov, okq, q, fs)
    reasons = [f_.message if f_ else None for f_ in failures]
    for c in np.flatnonzero(good & ~sol.ok).tolist():
        reasons[c] = sol.reason[c]
        failures[c] = sol.failure[c]
    cols = Columns(okq, reasons, failures, np.full(okq.shape, q), (z.imag > 0) & okq[:, None], z, cz, f, zeta, cfz,
                         sol.sigma2, sol.theta, None)
    out = []
    c0 = 0
    for (i, _, _, st), sp in zip(order, speed):
        out.append((i, (estimates(cols, c0, st, cfg, sp), st)))
        c0 += st.channels
    return out
