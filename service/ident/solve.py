"""Solving the statistics of :mod:`service.ident.rls`: the weighted normal equations per channel.

Solution (``A = R[:n,:n]``, ``b = R[:n,n]``, ``A2 = R2[:n,:n]``, ``w`` the weights):

    theta   = A^-1 b
    SSR     = R[n,n] - b^H theta                      (weighted residual sum of squares)
    sigma^2 = SSR / (sum w - tr(A^-1 A2))             (unbiased for fixed regressors)
    Cov     = sigma^2 A^-1 A2 A^-1                    (sandwich; = sigma^2 A^-1 when lambda = 1)

``sigma^2 A^-1`` alone would overstate the variance by about ``(1+lambda)/(1-lambda)`` vs
``1/(1-lambda)`` samples of memory, i.e. ~2x (design.md section 2). A channel that cannot be
solved comes back ``ok = False`` with a :class:`~service.ident.failures.Failure` and a reason.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.ident.failures import Failure
from service.ident.rls import EwlsState

__all__ = ["Solution", "solve", "solve_with_ridge"]


@dataclass
class Solution:
    """Least-squares solution for every channel (arrays over C)."""

    theta: np.ndarray    # (C, n)  [phi_1..phi_q, exogenous]
    cov: np.ndarray      # (C, n, n)
    sigma2: np.ndarray   # (C,)
    dof: np.ndarray      # (C,) effective residual degrees of freedom
    ok: np.ndarray       # (C,) bool
    reason: list         # (C,) str | None, the detail of failure
    failure: list        # (C,) Failure | None


def _inv_batched(A: np.ndarray) -> np.ndarray:
    """Batched inverse; an exactly singular matrix (LinAlgError for the whole batch) gets nan
    without affecting the others."""
    try:
        return np.linalg.inv(A)
    except np.linalg.LinAlgError:
        out = np.empty_like(A)
        for i in range(A.shape[0]):
            try:
                out[i] = np.linalg.inv(A[i])
            except np.linalg.LinAlgError:
                out[i] = np.nan
        return out


def _select(M: np.ndarray, idx: np.ndarray) -> np.ndarray:
    return M[:, idx][:, :, idx]


def solve(state: EwlsState, order: int | None = None, min_rows: int | None = None,
          rcond: float = 1e-12, exo_ridge: float = 0.0) -> Solution:
    """Solve the weighted normal equations for AR order ``order`` (<= state.p, default state.p).

    Channels whose normal matrix is singular or ill-conditioned (``rcond`` on the diagonally scaled
    matrix), or that have too few rows (fewer than ``min_rows``, default ``2 n``), come back with
    ``ok = False`` and a reason; their theta/cov are nan. Exogenous columns that are identically
    zero in the statistics (never excited) are dropped: coefficient 0, zero variance.
    exo_ridge > 0 adds ``exo_ridge * diag`` to the exogenous block of the normal matrix: lagged
    harmonic regressors are exactly collinear at constant speed, and this keeps the AR part (which
    the collinearity does not touch) solvable; it changes the solution by O(exo_ridge).
    """
    q = state.p if order is None else int(order)
    if not 0 <= q <= state.p:
        raise ValueError(f"order {q} outside 0..{state.p}")
    with np.errstate(all="ignore"):   # pathological statistics are flagged below, not warned about
        return _solve(state, q, min_rows, rcond, exo_ridge)


def _solve(state, q, min_rows, rcond, exo_ridge):
    p, E = state.p, state.n_exo
    m = p + E + 1
    idx = np.r_[np.arange(q), np.arange(p, p + E)].astype(int)
    n = idx.size
    C = state.channels
    if q == p:   # all lags and exogenous columns: a view, no gather
        A = state.R[:, :n, :n]
        A2 = A if state.R2 is None else state.R2[:, :n, :n]
    else:
        A = _select(state.R, idx)
        A2 = A if state.R2 is None else _select(state.R2, idx)
    b = state.R[:, idx, m - 1]
    syy = state.R[:, m - 1, m - 1].real
    min_rows = 2 * n + 1 if min_rows is None else min_rows
    reason: list = [None] * C
    failure: list = [None] * C
    ok = np.ones(C, bool)
    # exogenous columns that were never excited (all-zero: harmonics requested but no angle seen
    # yet) are left out of the model: coefficient 0, no variance, no degree of freedom used
    diag = np.einsum("cii->ci", A).real
    inact = np.zeros((C, n), bool)
    inact[:, q:] = diag[:, q:] == 0
    n_inact = inact.sum(axis=1)
    if n_inact.any():
        pair = inact[:, :, None] | inact[:, None, :]
        eye_n = np.broadcast_to(np.eye(n, dtype=bool), (C, n, n))
        A = np.where(pair, eye_n, A)
        A2 = np.where(pair, eye_n, A2)
        b = np.where(inact, 0, b)
    if exo_ridge > 0 and n > q:
        A = A.copy()
        k = np.arange(q, n)
        A[:, k, k] = A[:, k, k] * (1.0 + exo_ridge)
    short = state.rows < np.maximum(min_rows, n - n_inact + 1)
    d = np.sqrt(np.abs(np.einsum("cii->ci", A).real))
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_d = np.where(d > 0, 1.0 / d, 0.0)
    As = A * inv_d[:, :, None] * inv_d[:, None, :]
    eye = np.eye(n)
    pre_bad = short | ~np.isfinite(syy) | (d == 0).any(axis=1) | ~np.isfinite(As).all(axis=(1, 2))
    Asafe = np.where(pre_bad[:, None, None], eye, As)
    # scaled solve: A = D As D -> A^-1 = D^-1 As^-1 D^-1
    Ainv_s = _inv_batched(Asafe) if n else np.zeros((C, 0, 0))
    if n:
        # reciprocal condition number (1-norm) of the scaled matrix: As has a unit diagonal, so
        # this is a scale-free test of (near-)collinear regressors
        n1 = np.abs(Asafe).sum(axis=1).max(axis=1) * np.abs(Ainv_s).sum(axis=1).max(axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            singular = ~(1.0 / n1 > rcond) | (d == 0).any(axis=1)
    else:
        singular = np.zeros(C, bool)
    bad = pre_bad | singular
    ok &= ~bad
    Ainv_s[bad] = eye
    Ainv = Ainv_s * inv_d[:, :, None] * inv_d[:, None, :]
    theta = np.einsum("cij,cj->ci", Ainv, b)
    ssr = syy - np.einsum("ci,ci->c", np.conj(b), theta).real
    if state.R2 is None:
        tr = np.full(C, float(n))
        sand = Ainv
    else:
        sand = Ainv @ A2 @ Ainv
        tr = np.einsum("cij,cji->c", Ainv, A2).real
    dof = state.sw - (tr - n_inact)
    with np.errstate(divide="ignore", invalid="ignore"):
        sigma2 = np.where(dof > 0, np.maximum(ssr, 0.0) / dof, np.nan)
    cov = sigma2[:, None, None] * sand
    if n_inact.any():
        cov = np.where(inact[:, :, None] | inact[:, None, :], 0.0, cov)
    nodof = ~(dof > 0)
    for c in np.flatnonzero(~ok | nodof):
        if short[c]:
            failure[c] = Failure.too_few_samples
            reason[c] = (f"too few samples: {int(state.rows[c])} regression rows, "
                         f"need >= {max(min_rows, n - int(n_inact[c]) + 1)}")
        else:
            failure[c] = (Failure.singular if singular[c] else
                          Failure.non_finite_statistics if not np.isfinite(syy[c]) else Failure.no_dof)
            reason[c] = failure[c].message
    ok &= ~nodof
    theta[~ok] = np.nan
    cov[~ok] = np.nan
    sigma2 = np.where(ok, sigma2, np.nan)
    return Solution(theta=theta, cov=cov, sigma2=sigma2, dof=dof, ok=ok, reason=reason, failure=failure)


def solve_with_ridge(state: EwlsState, order: int, ridge: float) -> Solution:
    """:func:`solve`; channels found singular are solved again with the exogenous ridge (lagged
    harmonics at constant speed), so the ridge never touches a well-posed problem."""
    sol = solve(state, order=order)
    if ridge:
        redo = np.array([not o and f is Failure.singular for o, f in zip(sol.ok, sol.failure)])
        if redo.any():
            s2 = solve(state, order=order, exo_ridge=ridge)
            for name in ("theta", "cov", "sigma2", "dof", "ok"):
                getattr(sol, name)[redo] = getattr(s2, name)[redo]
            for c in np.flatnonzero(redo):
                sol.reason[c] = s2.reason[c]
                sol.failure[c] = s2.failure[c]
    return sol
