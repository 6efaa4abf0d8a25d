"""Identification of many windows at once (the worker's drained batch): :func:`identify_many`.

``identify_window`` costs ~1 ms of numpy call overhead per window whatever the channel count: the
normal-equation solve, the AR roots, the root and (f, zeta) covariances are small batched array
operations. Here each window still adds its samples to its *own* state (the per-point RLS
statistics, :func:`service.ident.rls.update`: the exogenous regressors differ between points, the
shaft angles do), but the solve and everything after it run once over the channels of all windows
stacked, and only the mode tracking and the Pole objects stay per window.

Results equal ``identify_window(y, fs, angle=angle, config=config, state=state)`` window by window
(the tests hold them equal to round-off). Configurations the stacked path does not cover (order
"auto", lagged harmonic regressors, complex channels) go through ``identify_window`` unchanged.
The states passed in one call must be distinct objects (they are updated in place): a caller with
several windows of one point splits them into successive calls, as the worker does.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from schemas.poles import Pole
from service.ident import ChannelEstimate, IdentConfig, IdentState, identify_window
from service.ident import core, rls
from service.ident import poles as pm

__all__ = ["identify_many", "stackable"]


def stackable(config: IdentConfig) -> bool:
    """True when :func:`identify_many` solves windows of this configuration stacked."""
    return config.order != "auto" and config.harmonic_lags == 0


def identify_many(windows: Sequence[tuple[np.ndarray, float, np.ndarray | None, object | None]],
                  config: IdentConfig) -> list[tuple[list[ChannelEstimate], object]]:
    """``[(y, fs, angle, state), ...]`` -> ``[(estimates, new_state), ...]`` as identify_window.

    y: (C, N) real displacement [m]; fs [Hz]; angle: (N,) shaft angle [rad] or None; state: the
    previous state of that window's channel set, or None. Raises ValueError for malformed
    arguments as identify_window does, and for a state object passed twice.
    """
    out: list = [None] * len(windows)
    seen: set[int] = set()
    for _, _, _, s in windows:
        if s is not None:
            if id(s) in seen:
                raise ValueError("identify_many: one state object passed for two windows")
            seen.add(id(s))
    todo = []  # (index, y, fs, angle, st, reasons, good, speed)
    for i, (y, fs, angle, state) in enumerate(windows):
        y = np.asarray(y)
        if not stackable(config) or np.iscomplexobj(y) or y.ndim != 2 or y.shape[0] == 0:
            out[i] = identify_window(y, fs, angle=angle, config=config, state=state)
            continue
        todo.append((i, *_update(y, fs, angle, config, state)))
    # one stacked solve per sample rate (the pole conversion depends on it)
    for fs in {t[2] for t in todo}:
        group = [t for t in todo if t[2] == fs]
        for (i, *_), res in zip(group, _solve_stacked(group, fs, config)):
            out[i] = res
    return out


def _update(y, fs, angle, cfg, state):  # noqa: ANN001, ANN202
    """The statistics update of :func:`service.ident.core.identify_arrays` (harmonic_lags = 0,
    contiguous, no restart, no transient reset: the worker's calls)."""
    if not (np.isfinite(fs) and fs > 0):
        raise ValueError(f"fs must be a positive number, got {fs}")
    C, N = y.shape
    y = y.astype(np.float64, copy=False)
    if angle is not None:
        angle = np.asarray(angle, float)
        if angle.shape != (N,):
            raise ValueError(f"angle must have shape ({N},), got {angle.shape}")
    if state is not None and not isinstance(state, IdentState):
        raise ValueError("state must be the object returned by a previous identify_window call")
    st = state if state is not None and state.matches(cfg, fs, C, False) else core._new_state(cfg, fs, C, False)
    reasons: list = [None] * C

    def screen(fin, span, scale):  # noqa: ANN001, ANN202
        g, r = core._screen(y, fin, span, scale)
        reasons[:] = r
        return g

    row_ok = None
    n_exo = st.ewls.n_exo
    speed = core._speed_rpm(angle, fs)
    if angle is not None and not core._rotating(angle):
        angle = None
    if cfg.harmonics > 0 and angle is not None:
        a_ok = np.isfinite(angle)
        row_ok = a_ok if not a_ok.all() else None
        x = rls.exogenous(np.where(a_ok, angle, 0.0), N, cfg.harmonics, cfg.intercept)
        x = np.where(np.isfinite(x), x, 0.0)
    else:
        st.angle_tail = None
        x = np.zeros((N, n_exo))
        if cfg.intercept:
            x[:, 0] = 1.0
    good = rls.update(st.ewls, y, x, row_ok=row_ok, screen=screen)
    for c in np.flatnonzero(~good):
        if reasons[c] is None:
            reasons[c] = "samples too large: statistics overflowed, channel state reset"
    st.windows += 1
    return y, fs, angle, st, reasons, good, speed


def _solve_stacked(group, fs, cfg):  # noqa: ANN001, ANN202
    q = int(cfg.order)
    sts = [t[4] for t in group]
    e0 = sts[0].ewls
    R2 = None if e0.R2 is None else np.concatenate([s.ewls.R2 for s in sts])
    stacked = rls.EwlsState(p=e0.p, n_exo=e0.n_exo, lam=e0.lam, R=np.concatenate([s.ewls.R for s in sts]), R2=R2,
                            sw=np.concatenate([s.ewls.sw for s in sts]), sw2=np.concatenate([s.ewls.sw2 for s in sts]),
                            rows=np.concatenate([s.ewls.rows for s in sts]),
                            tail=np.concatenate([s.ewls.tail for s in sts]),
                            tail_ok=np.concatenate([s.ewls.tail_ok for s in sts]))
    good = np.concatenate([t[6] for t in group])
    sol = rls.solve(stacked, order=q)
    okq = sol.ok & good
    phi = np.where(okq[:, None], sol.theta[:, :q], 0)
    cphi = np.where(okq[:, None, None], sol.cov[:, :q, :q], 0)
    z = pm.ar_roots(phi)
    cz = pm.root_covariance(z, phi, cphi)
    f, zeta = pm.z_to_fzeta(z, fs)
    cfz = pm.fzeta_covariance(z, cz, fs)
    nanc = ~okq
    z[nanc] = np.nan
    for a in (cz, f, zeta, cfz):
        a[nanc] = np.nan
    report = (z.imag > 0) & okq[:, None]
    # bulk conversion to Python lists, as identify_window does
    ok_l, rep_l, f_l, ze_l = okq.tolist(), report.tolist(), f.tolist(), zeta.tolist()
    zr_l, zi_l, cz_l, cf_l, s2_l = z.real.tolist(), z.imag.tolist(), cz.tolist(), cfz.tolist(), sol.sigma2.tolist()
    out = []
    c0 = 0
    for _, y, _, _, st, reasons, good_w, speed in group:
        C = st.channels
        f_rot = speed / 60.0 if np.isfinite(speed) else np.nan
        ests = []
        for k in range(C):
            c = c0 + k
            reason = reasons[k]
            if good_w[k] and not sol.ok[c]:
                reason = sol.reason[c]
            if not ok_l[c]:
                ests.append(ChannelEstimate(ok=False, reason=reason, order=q, poles=[], speed_rpm=speed))
                continue
            cand, real = [], []
            for j in range(q):
                if not rep_l[c][j]:
                    if zi_l[c][j] == 0.0:
                        real.append(complex(zr_l[c][j], 0.0))
                    continue
                cfj, czj = cf_l[c][j], cz_l[c][j]
                if not all(math.isfinite(v) for row in (cfj[0], cfj[1], czj[0], czj[1]) for v in row):
                    continue
                cand.append(dict(f_hz=f_l[c][j], zeta=ze_l[c][j], re=zr_l[c][j], im=zi_l[c][j],
                                 f_sd=math.sqrt(cfj[0][0]) if cfj[0][0] >= 0 else math.nan,
                                 zeta_sd=math.sqrt(cfj[1][1]) if cfj[1][1] >= 0 else math.nan,
                                 cov_z=czj, cov_fz=cfj))
            if cfg.track:
                modes, harmonic = st.trackers[k].assign(cand, f_rot, cfg.harmonic_tol, cfg.sigma)
            else:
                modes, harmonic = list(range(len(cand))), [0] * len(cand)
            items = sorted(zip(cand, modes, harmonic), key=lambda it: it[0]["f_hz"])
            ests.append(ChannelEstimate(
                ok=True, reason=None, order=q, poles=[Pole.model_construct(mode=mo, harmonic=h, **d) for d, mo, h in items],
                real_poles=real, stable=None, sigma2=s2_l[c], speed_rpm=speed, theta=sol.theta[c].copy()))
        out.append((ests, st))
        c0 += C
    return out
