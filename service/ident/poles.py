"""Pole math: AR coefficients -> z-plane roots -> (f, zeta), each with its covariance.

Plain array functions, vectorised over any leading axes ``...``. Conventions (design.md section 2):

* AR(p): ``y_t = sum_k phi_k y_{t-k} + e_t``; the poles are the roots of
  ``A(z) = z^p - phi_1 z^{p-1} - ... - phi_p``. (statsmodels ``AutoReg.roots`` returns ``1/z``;
  MATLAB's ``a_k`` is ``-phi_k``.)
* ``s = ln(z) * fs`` [1/s], ``f = |s| / (2 pi)`` [Hz], ``zeta = -Re(s) / |s|`` [-].
* ``dz_i/dphi_k = z_i^(p-k) / A'(z_i)`` (implicit differentiation of ``A(z_i) = 0``), so
  ``Cov(Re z, Im z) = J Cov(phi) J^T`` with ``J`` the 2 x p real Jacobian, and
  ``Cov(f, zeta) = G Cov(Re z, Im z) G^T`` with ``G`` the Jacobian of ``(Re z, Im z) -> (f, zeta)``.
* A ``sigma``-ellipse is ``{x : (x - m)^T C^-1 (x - m) <= sigma^2}``; in 2-D it holds
  ``1 - exp(-sigma^2 / 2)`` of a Gaussian's mass (98.89 % at sigma = 3).

For complex coefficients (the ``x + j y`` whirl signal) the estimation error is taken as proper
(circular): ``Var(z) = g^T C g^*`` and ``Cov(Re z, Im z) = Var(z)/2 * I``.
"""
from __future__ import annotations

import numpy as np

__all__ = [
    "ar_roots",
    "ar_root_jacobian",
    "root_covariance",
    "z_to_fzeta",
    "fzeta_jacobian",
    "fzeta_covariance",
    "fzeta_to_z",
    "mahalanobis2",
    "ellipse",
    "coverage_probability",
]


def ar_roots(phi: np.ndarray) -> np.ndarray:
    """Roots of ``z^p - phi_1 z^{p-1} - ... - phi_p`` (the AR poles), shape ``(..., p)``.

    phi: ``(..., p)`` real or complex AR coefficients. Roots come from the eigenvalues of the
    companion matrix (what ``np.roots`` does), batched; p = 1 and p = 2 use the closed forms.
    Order of the roots: ascending ``angle(z)`` then ascending ``|z|``; for real phi a conjugate
    pair is therefore ``(z*, z)``.
    """
    phi = np.asarray(phi)
    p = phi.shape[-1]
    if p == 0:
        return np.zeros(phi.shape, dtype=complex)
    if p == 1:
        z = phi.astype(complex)
    elif p == 2:
        # z^2 - phi1 z - phi2 = 0
        a1, a2 = phi[..., 0].astype(complex), phi[..., 1].astype(complex)
        d = np.sqrt(a1 * a1 + 4.0 * a2)
        z = np.stack([(a1 - d) / 2.0, (a1 + d) / 2.0], axis=-1)
        if not np.iscomplexobj(phi):
            # exact conjugate symmetry and exactly real roots when the discriminant is >= 0
            disc = (phi[..., 0] ** 2 + 4.0 * phi[..., 1])[..., None]
            z = np.where(disc >= 0, z.real + 0j, z)
            z = np.where(disc < 0, z.real + 1j * np.abs(z.imag) * np.array([-1.0, 1.0]), z)
    else:
        comp = np.zeros(phi.shape[:-1] + (p, p), dtype=np.result_type(phi.dtype, float))
        comp[..., 0, :] = phi
        idx = np.arange(p - 1)
        comp[..., idx + 1, idx] = 1.0
        z = np.linalg.eigvals(comp).astype(complex)
        if not np.iscomplexobj(phi):
            # LAPACK returns exact conjugate pairs for real input; snap tiny imag of real roots
            z = np.where(np.abs(z.imag) <= 1e-14 * np.maximum(np.abs(z), 1e-300), z.real + 0j, z)
    key = np.angle(z) + 1e-9 * np.abs(z)
    order = np.argsort(key, axis=-1, kind="stable")
    return np.take_along_axis(z, order, axis=-1)


def _poly_derivative(z: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """A'(z) for ``A(z) = z^p - sum_k phi_k z^{p-k}``; z ``(..., r)``, phi ``(..., p)``."""
    p = phi.shape[-1]
    out = p * z ** (p - 1)
    for k in range(1, p):
        out = out - (p - k) * phi[..., k - 1, None] * z ** (p - k - 1)
    return out


def ar_root_jacobian(z: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Complex Jacobian ``dz_i/dphi_k = z_i^(p-k) / A'(z_i)``, shape ``(..., r, p)``.

    z: ``(..., r)`` roots (any subset of the roots of A), phi: ``(..., p)`` coefficients.
    A repeated root has A'(z) = 0 and an infinite derivative; the result is then inf/nan, which
    callers treat as "no covariance".
    """
    phi = np.asarray(phi)
    p = phi.shape[-1]
    dA = _poly_derivative(z, phi)
    powers = np.arange(p - 1, -1, -1)  # k = 1..p -> p-k
    with np.errstate(divide="ignore", invalid="ignore"):
        return z[..., None] ** powers / dA[..., None]


def root_covariance(z: np.ndarray, phi: np.ndarray, cov_phi: np.ndarray) -> np.ndarray:
    """2 x 2 covariance of ``(Re z_i, Im z_i)`` for every root, shape ``(..., r, 2, 2)``.

    cov_phi: ``(..., p, p)`` covariance of phi (real symmetric for real phi; for complex phi the
    Hermitian ``E[d phi d phi^H]`` of a proper estimate).
    """
    g = ar_root_jacobian(z, phi)  # (..., r, p)
    if not np.iscomplexobj(phi) and not np.iscomplexobj(cov_phi):
        jr = np.stack([g.real, g.imag], axis=-2)  # (..., r, 2, p)
        c = cov_phi[..., None, :, :]
        return jr @ c @ np.swapaxes(jr, -1, -2)
    v = np.einsum("...rk,...kl,...rl->...r", g, cov_phi, g.conj()).real
    out = np.zeros(z.shape + (2, 2))
    out[..., 0, 0] = out[..., 1, 1] = v / 2.0
    return out


def z_to_fzeta(z: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """``(f [Hz], zeta [-])`` of z-plane poles: ``s = ln(z) fs``, ``f = |s|/2pi``, ``zeta = -Re s/|s|``.

    A real positive pole inside the unit circle has zeta = 1 (no oscillation); f is then its
    decay rate over 2 pi.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.log(np.asarray(z, dtype=complex)) * fs
        a = np.abs(s)
        return a / (2 * np.pi), -s.real / a


def fzeta_to_z(f_hz: np.ndarray, zeta: np.ndarray, fs: float) -> np.ndarray:
    """Inverse of :func:`z_to_fzeta` for the upper half plane: ``z = exp(s / fs)``,
    ``s = -zeta w + j w sqrt(1 - zeta^2)``, ``w = 2 pi f``."""
    w = 2 * np.pi * np.asarray(f_hz, dtype=float)
    zeta = np.asarray(zeta, dtype=float)
    s = -zeta * w + 1j * w * np.sqrt(np.clip(1 - zeta**2, 0, None))
    return np.exp(s / fs)


def fzeta_jacobian(z: np.ndarray, fs: float) -> np.ndarray:
    """Jacobian of ``(Re z, Im z) -> (f, zeta)``, shape ``(..., 2, 2)``.

    ``ds/dz = fs / z`` (holomorphic), as a real 2 x 2 map ``[[a, -b], [b, a]]`` with ``a + jb = fs/z``;
    ``df/d(sr, si) = (sr, si) / (2 pi |s|)``, ``dzeta/d(sr, si) = (-si^2, sr si) / |s|^3``.
    """
    z = np.asarray(z, dtype=complex)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.log(z) * fs
        c = fs / z
        a, b = c.real, c.imag
        sr, si = s.real, s.imag
        m = np.abs(s)
        dsdz = np.stack([np.stack([a, -b], -1), np.stack([b, a], -1)], -2)
        g = np.stack(
            [np.stack([sr / (2 * np.pi * m), si / (2 * np.pi * m)], -1),
             np.stack([-(si**2) / m**3, sr * si / m**3], -1)],
            -2,
        )
    return g @ dsdz


def fzeta_covariance(z: np.ndarray, cov_z: np.ndarray, fs: float) -> np.ndarray:
    """Covariance of ``(f, zeta)`` from the covariance of ``(Re z, Im z)``, shape ``(..., 2, 2)``."""
    g = fzeta_jacobian(z, fs)
    return g @ cov_z @ np.swapaxes(g, -1, -2)


def mahalanobis2(x: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Squared Mahalanobis distance ``(x - m)^T C^-1 (x - m)`` over the last axis (2-D closed form
    for 2 x 2, general solve otherwise). Singular or non-finite covariance gives inf."""
    d = np.asarray(x, float) - np.asarray(mean, float)
    cov = np.asarray(cov, float)
    if cov.shape[-1] == 2:
        a, b, c = cov[..., 0, 0], cov[..., 0, 1], cov[..., 1, 1]
        det = a * c - b * b
        with np.errstate(divide="ignore", invalid="ignore"):
            r = (c * d[..., 0] ** 2 - 2 * b * d[..., 0] * d[..., 1] + a * d[..., 1] ** 2) / det
        return np.where((det > 0) & np.isfinite(r), r, np.inf)
    sol = np.linalg.solve(cov, d[..., None])[..., 0]
    return np.einsum("...i,...i->...", d, sol)


def ellipse(mean: np.ndarray, cov: np.ndarray, sigma: float = 3.0, n: int = 73) -> np.ndarray:
    """Points ``(n, 2)`` on the boundary of the sigma-ellipse of a 2-D Gaussian (closed: the first
    point is repeated last). ``mean`` (2,), ``cov`` (2, 2)."""
    w, v = np.linalg.eigh(np.asarray(cov, float))
    t = np.linspace(0, 2 * np.pi, n)
    circle = np.stack([np.cos(t), np.sin(t)], -1)
    return np.asarray(mean, float) + sigma * (circle * np.sqrt(np.clip(w, 0, None))) @ v.T


def coverage_probability(sigma: float, dim: int = 2) -> float:
    """Probability mass of a Gaussian inside its sigma-ellipsoid (chi-square CDF at sigma^2)."""
    from scipy.stats import chi2

    return float(chi2.cdf(sigma**2, dim))
