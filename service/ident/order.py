"""AR order selection on the accumulated statistics, and a stabilisation check across orders.

All orders 1..P are solved from one state (the Gram matrix of lags 1..P holds every lower order's
normal equations over the same rows), so the criteria compare models on identical data:

    AIC(q)  = n ln sigma_ML^2 + 2 k
    MDL(q)  = n ln sigma_ML^2 + k ln n                 (= BIC; Rissanen 1978)
    AICc(q) = AIC(q) + 2 k (k + 1) / (n - k - 1)       (finite-sample correction, Hurvich & Tsai 1989)

with ``k = q + E`` parameters (E exogenous regressors), ``n`` the effective number of rows (the sum
of the forgetting weights) and ``sigma_ML^2 = SSR / n``. AIC under-penalises (tends to over-order);
MDL is consistent.
"""
from __future__ import annotations

import numpy as np

from service.ident import poles as pm
from service.ident import rls, solve

__all__ = ["criterion_values", "select_order", "stable_poles", "information_criterion"]


def information_criterion(ssr: np.ndarray, n: np.ndarray, k: int | np.ndarray, kind: str = "mdl") -> np.ndarray:
    """AIC / MDL / AICc from the residual sum of squares ``ssr``, ``n`` rows, ``k`` parameters."""
    ssr = np.asarray(ssr, float)
    n = np.asarray(n, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        ll = n * np.log(ssr / n)
        if kind == "aic":
            return ll + 2 * k
        if kind == "mdl":
            return ll + k * np.log(n)
        if kind == "aicc":
            return ll + 2 * k + np.where(n - k - 1 > 0, 2 * k * (k + 1) / (n - k - 1), np.inf)
    raise ValueError(f"unknown criterion {kind!r}")


def criterion_values(state: rls.EwlsState, kind: str = "mdl", max_order: int | None = None,
                     exo_ridge: float = 0.0) -> np.ndarray:
    """Criterion for orders 1..P, shape (C, P); inf where the order cannot be solved."""
    P = state.p if max_order is None else min(max_order, state.p)
    out = np.full((state.channels, P), np.inf)
    for q in range(1, P + 1):
        sol = solve.solve(state, order=q)
        if exo_ridge and not sol.ok.all():
            s2 = solve.solve(state, order=q, exo_ridge=exo_ridge)
            redo = ~sol.ok & s2.ok
            sol.sigma2[redo], sol.dof[redo], sol.ok[redo] = s2.sigma2[redo], s2.dof[redo], True
        ssr = sol.sigma2 * sol.dof
        v = information_criterion(ssr, state.sw, q + state.n_exo, kind)
        out[:, q - 1] = np.where(sol.ok & np.isfinite(v), v, np.inf)
    return out


def select_order(state: rls.EwlsState, kind: str = "mdl", max_order: int | None = None,
                 exo_ridge: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Order minimising the criterion per channel (C,) and the criterion table (C, P).
    Channels where no order solves get order 1 (and their solve reports the reason)."""
    crit = criterion_values(state, kind, max_order, exo_ridge)
    orders = np.argmin(crit, axis=1) + 1
    orders = np.where(np.isfinite(crit).any(axis=1), orders, 1)
    return orders, crit


def stable_poles(roots_by_order: list[np.ndarray], fs: float, df_rel: float = 0.01,
                 dzeta_rel: float = 0.05, need: int = 1) -> list[np.ndarray]:
    """Stabilisation check (as in a stabilisation diagram): a pole of order q is stable when each of
    the ``need`` preceding entries of the list has a pole within ``df_rel`` relative frequency and
    ``dzeta_rel`` relative damping, the tolerances growing with the distance in the list (k times
    for the k-th preceding entry, as the steps between consecutive orders add up). roots_by_order:
    z-plane roots of consecutive orders (1-D arrays, lowest order first).
    Returns a boolean array per order (the first ``need`` orders are all False)."""
    fz = [pm.z_to_fzeta(np.asarray(r), fs) for r in roots_by_order]
    out = []
    for q, (f, z) in enumerate(fz):
        st = np.zeros(len(f), bool)
        if q >= need:
            st[:] = True
            for back in range(1, need + 1):
                fb, zb = fz[q - back]
                if len(fb) == 0:
                    st[:] = False
                    continue
                okf = np.abs(f[:, None] - fb[None, :]) <= back * df_rel * np.abs(f[:, None])
                okz = np.abs(z[:, None] - zb[None, :]) <= back * dzeta_rel * np.abs(z[:, None])
                st &= (okf & okz).any(axis=1)
        out.append(st)
    return out
