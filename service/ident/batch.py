"""Batch AR(p) estimators on one record (or a stack of records): plain array functions.

Every function takes ``x`` of shape ``(..., N)`` (the last axis is time; leading axes are independent
records, e.g. channels or trials) and returns ``(phi, sigma2)`` with ``phi`` of shape ``(..., p)`` in
the convention ``x_t = sum_k phi_k x_{t-k} + e_t`` (poles: :func:`service.ident.poles.ar_roots`;
``spectrum`` and MATLAB return ``a_k = -phi_k``) and ``sigma2`` the innovation variance.

* :func:`yule_walker` -- autocorrelation method, Levinson-Durbin recursion (biased ``"mle"``
  autocovariance, 1/N, or ``"adjusted"``, 1/(N-k)). Always stable for "mle"; biased for short data.
* :func:`burg` -- minimises forward + backward prediction error over reflection coefficients
  (Marple 1987 ch. 8); ``sigma2 = sum(e_f^2 + e_b^2) / (2 (N - p))``, as statsmodels reports.
* :func:`covariance` -- forward least squares over t = p..N-1 (no windowing); ``sigma2 = SSR/(N-p)``.
* :func:`modified_covariance` -- forward-backward least squares;
  ``sigma2 = SSR_fb / (2 (N - p))``.

:func:`ar_fit` wraps them and adds the asymptotic parameter covariance ``sigma2 Gamma_p^-1 / n``
(``Gamma_p`` the p x p autocovariance Toeplitz matrix, n the number of prediction rows; for the
covariance methods the exact ``sigma2 (Phi^T Phi)^-1`` of the normal equations), ready for
:func:`service.ident.poles.root_covariance`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["yule_walker", "burg", "covariance", "modified_covariance", "ar_fit", "ArFit", "lagged"]

METHODS = ("burg", "yule_walker", "covariance", "modified_covariance")


def _prep(x, order, demean):
    x = np.asarray(x)
    if not np.iscomplexobj(x):
        x = x.astype(float)
    order = int(order)
    if order < 1:
        raise ValueError(f"order must be >= 1, got {order}")
    if x.shape[-1] <= order + 1:
        raise ValueError(f"record of {x.shape[-1]} samples is too short for order {order}")
    if not np.isfinite(x).all():
        raise ValueError("record contains nan or inf")
    if demean:
        x = x - x.mean(axis=-1, keepdims=True)
    return x, order


def lagged(x: np.ndarray, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Forward-prediction design: ``Phi (..., N-p, p)`` with ``Phi[t, k-1] = x[p+t-k]`` and target
    ``x[p:]`` of shape ``(..., N-p)``."""
    x = np.asarray(x)
    N = x.shape[-1]
    cols = [x[..., order - k:N - k] for k in range(1, order + 1)]
    return np.stack(cols, axis=-1), x[..., order:]


def _levinson(r: np.ndarray, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Levinson-Durbin on autocovariances ``r (..., p+1)``: returns phi ``(..., p)``, error power."""
    phi = np.zeros(r.shape[:-1] + (order,), dtype=r.dtype)
    err = r[..., 0].real.astype(float).copy()
    for k in range(order):
        acc = r[..., k + 1] - np.einsum("...j,...j->...", phi[..., :k], r[..., k:0:-1]) if k else r[..., 1]
        refl = acc / err
        if k:
            phi[..., :k] = phi[..., :k] - refl[..., None] * np.conj(phi[..., k - 1::-1])
        phi[..., k] = refl
        err = err * (1 - np.abs(refl) ** 2)
    return phi, err


def autocovariance(x: np.ndarray, maxlag: int, method: str = "mle") -> np.ndarray:
    """``r_k = sum_t x_{t+k} x_t^* / d_k`` for k = 0..maxlag; ``d_k = N`` ("mle") or ``N - k``
    ("adjusted"). x is used as given (demean before if wanted)."""
    N = x.shape[-1]
    r = np.stack([np.einsum("...t,...t->...", x[..., k:], np.conj(x[..., :N - k])) for k in range(maxlag + 1)], -1)
    if method == "mle":
        return r / N
    if method == "adjusted":
        return r / (N - np.arange(maxlag + 1))
    raise ValueError(f"method must be 'mle' or 'adjusted', got {method!r}")


def yule_walker(x: np.ndarray, order: int, method: str = "mle", demean: bool = True
                ) -> tuple[np.ndarray, np.ndarray]:
    """Yule-Walker AR(p): solve ``Gamma_p phi = r_{1..p}`` (Levinson-Durbin);
    ``sigma2 = r_0 - phi . r_{1..p}``. Matches ``statsmodels...yule_walker(x, p, method)`` (which
    returns sqrt(sigma2)) and ``spectrum.aryule`` (norm="biased", no demeaning, ``a = -phi``)."""
    x, order = _prep(x, order, demean)
    r = autocovariance(x, order, method)
    phi, _ = _levinson(r, order)
    sigma2 = (r[..., 0] - np.einsum("...k,...k->...", phi, np.conj(r[..., 1:]))).real
    return phi, sigma2


def burg(x: np.ndarray, order: int, demean: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Burg's method. The order-m reflection coefficient minimises the summed forward and backward
    prediction error powers, ``k_m = -2 sum e_f b^* / sum(|e_f|^2 + |b|^2)``; the AR polynomial
    follows by the Levinson step. Matches ``statsmodels.regression.linear_model.burg`` (phi and
    sigma2) and ``spectrum.arburg`` (phi = -a)."""
    x, order = _prep(x, order, demean)
    N = x.shape[-1]
    ef = x.copy()      # forward errors, valid for t >= m
    eb = x.copy()      # backward errors
    a = np.zeros(x.shape[:-1] + (order,), dtype=x.dtype)  # A(z) = 1 + sum a_k z^-k
    for m in range(order):
        f = ef[..., m + 1:]
        b = eb[..., m:N - 1]
        num = -2.0 * np.einsum("...t,...t->...", f, np.conj(b))
        den = np.einsum("...t,...t->...", f, np.conj(f)).real + np.einsum("...t,...t->...", b, np.conj(b)).real
        k = num / den
        if m:
            a[..., :m] = a[..., :m] + k[..., None] * np.conj(a[..., m - 1::-1])
        a[..., m] = k
        f_new = f + k[..., None] * b
        b_new = b + np.conj(k)[..., None] * f
        ef[..., m + 1:] = f_new
        eb[..., m + 1:] = b_new
    f = ef[..., order:]
    b = eb[..., order:]
    sigma2 = (np.einsum("...t,...t->...", f, np.conj(f)).real
              + np.einsum("...t,...t->...", b, np.conj(b)).real) / (2.0 * (N - order))
    return -a, sigma2


def _lstsq_batched(A: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least squares over leading axes via QR (no normal-equation squaring of the condition)."""
    q, r = np.linalg.qr(A)
    qty = np.einsum("...tk,...t->...k", np.conj(q), y)
    theta = np.linalg.solve(r, qty[..., None])[..., 0]
    res = y - np.einsum("...tk,...k->...t", A, theta)
    return theta, np.einsum("...t,...t->...", res, np.conj(res)).real


def covariance(x: np.ndarray, order: int, demean: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Covariance method: ``min sum_{t=p}^{N-1} |x_t - sum_k phi_k x_{t-k}|^2``; sigma2 = SSR/(N-p).
    Equals ``statsmodels AutoReg(x, p, trend="n").fit()`` (params, sigma2) and ``spectrum.arcovar``."""
    x, order = _prep(x, order, demean)
    A, y = lagged(x, order)
    phi, ssr = _lstsq_batched(A, y)
    return phi, ssr / (x.shape[-1] - order)


def modified_covariance(x: np.ndarray, order: int, demean: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Modified covariance (forward-backward least squares): minimise the forward errors above plus
    the backward ``|x_{t-p} - sum_k phi_k^* x_{t-p+k}|^2`` over the same rows; sigma2 =
    SSR / (2 (N - p)). Equals ``spectrum.modcovar`` (phi = -a)."""
    x, order = _prep(x, order, demean)
    N = x.shape[-1]
    A, y = lagged(x, order)
    # backward: x_{t-p} = sum_k phi_k^* x_{t-p+k}  <=>  conj: x*_{t-p} = sum phi_k x*_{t-p+k}
    Ab = np.stack([np.conj(x[..., k:N - order + k]) for k in range(1, order + 1)], -1)
    yb = np.conj(x[..., :N - order])
    phi, ssr = _lstsq_batched(np.concatenate([A, Ab], -2), np.concatenate([y, yb], -1))
    return phi, ssr / (2.0 * (N - order))


@dataclass
class ArFit:
    phi: np.ndarray      # (..., p)
    sigma2: np.ndarray   # (...)
    cov: np.ndarray      # (..., p, p) covariance of phi
    method: str
    n: int               # prediction rows used for the covariance


def ar_fit(x: np.ndarray, order: int, method: str = "burg", demean: bool = True) -> ArFit:
    """Fit AR(p) with one of :data:`METHODS` and attach the parameter covariance (see module doc).

    x: ``(..., N)`` records [any unit]; returns :class:`ArFit` with phi, sigma2 [unit^2], cov.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    xd, order = _prep(x, order, demean)
    fn = {"burg": burg, "yule_walker": yule_walker, "covariance": covariance,
          "modified_covariance": modified_covariance}[method]
    phi, sigma2 = fn(xd, order, demean=False)
    N = xd.shape[-1]
    n = N - order
    if method in ("covariance", "modified_covariance"):
        A, _ = lagged(xd, order)
        G = np.einsum("...tk,...tl->...kl", np.conj(A), A)
        if method == "modified_covariance":
            Ab = np.stack([np.conj(xd[..., k:N - order + k]) for k in range(1, order + 1)], -1)
            G = G + np.einsum("...tk,...tl->...kl", np.conj(Ab), Ab)
            # each row pair carries the same innovation information twice: the forward-backward
            # normal matrix double counts, so scale back to the forward-only information
            G = G / 2.0
        cov = sigma2[..., None, None] * np.linalg.inv(G)
    else:
        r = autocovariance(xd, order - 1 if order > 1 else 0, "mle")
        idx = np.arange(order)
        lag = idx[None, :] - idx[:, None]
        Gm = np.where(lag[..., :, :] >= 0, r[..., np.abs(lag)], np.conj(r[..., np.abs(lag)]))
        cov = sigma2[..., None, None] * np.linalg.inv(Gm) / n
    return ArFit(phi=phi, sigma2=sigma2, cov=cov, method=method, n=n)
