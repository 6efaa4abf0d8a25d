"""Pole math: roots, Jacobians (against finite differences), f/zeta maps, ellipses."""
import numpy as np

from service.ident import poles as pm


def test_roots_match_numpy():
    rng = np.random.default_rng(0)
    for p in (1, 2, 3, 6):
        phi = rng.normal(scale=0.3, size=(5, p))
        z = pm.ar_roots(phi)
        for i in range(5):
            ref = np.roots(np.r_[1.0, -phi[i]])
            np.testing.assert_allclose(np.sort_complex(z[i]), np.sort_complex(ref), atol=1e-10)


def test_fzeta_roundtrip():
    f, zeta = np.array([44.0, 5.0, 200.0]), np.array([0.05, 0.3, 0.001])
    z = pm.fzeta_to_z(f, zeta, 512.0)
    f2, z2 = pm.z_to_fzeta(z, 512.0)
    np.testing.assert_allclose(f2, f, rtol=1e-12)
    np.testing.assert_allclose(z2, zeta, rtol=1e-10)


def _num_jac(fun, x, h=1e-7):
    x = np.asarray(x, float)
    cols = []
    for k in range(x.size):
        d = np.zeros_like(x)
        d[k] = h
        cols.append((fun(x + d) - fun(x - d)) / (2 * h))
    return np.stack(cols, -1)


def test_root_jacobian_finite_difference():
    phi = np.array([1.2, -0.5, 0.1, -0.3])
    z = pm.ar_roots(phi)
    J = pm.ar_root_jacobian(z, phi)

    def f(ph):
        r = pm.ar_roots(ph)
        return np.array([r[np.argmin(np.abs(r - zi))] for zi in z])

    Jn = _num_jac(lambda ph: f(ph).real, phi) + 1j * _num_jac(lambda ph: f(ph).imag, phi)
    np.testing.assert_allclose(J, Jn, atol=1e-6)


def test_fzeta_jacobian_finite_difference():
    z = complex(pm.fzeta_to_z(44.0, 0.05, 512.0))
    G = pm.fzeta_jacobian(np.array(z), 512.0)
    Gn = _num_jac(lambda v: np.array(pm.z_to_fzeta(v[0] + 1j * v[1], 512.0)), np.array([z.real, z.imag]))
    np.testing.assert_allclose(G, Gn, rtol=1e-6)


def test_root_covariance_monte_carlo():
    """Delta method against sampling phi from its Gaussian (small covariance: linear regime)."""
    rng = np.random.default_rng(1)
    phi = np.array([1.67, -0.947])
    C = np.array([[4e-5, -3.5e-5], [-3.5e-5, 4e-5]])
    samples = rng.multivariate_normal(phi, C, size=200000)
    z = pm.ar_roots(samples)[:, 1]
    emp = np.cov(np.stack([z.real, z.imag]))
    z0 = pm.ar_roots(phi)[1:]
    pred = pm.root_covariance(z0, phi, C)[0]
    np.testing.assert_allclose(pred, emp, rtol=0.03, atol=1e-8)


def test_ellipse_and_mahalanobis():
    mean = np.array([1.0, 2.0])
    cov = np.array([[2.0, 0.6], [0.6, 0.5]])
    pts = pm.ellipse(mean, cov, sigma=3.0)
    np.testing.assert_allclose(pm.mahalanobis2(pts, mean, cov), 9.0, rtol=1e-10)
    assert pm.mahalanobis2(mean, mean, np.zeros((2, 2))) == np.inf


def test_real_poles_exact():
    z = pm.ar_roots(np.array([[0.5, 0.2], [1.0, -0.9]]))
    assert np.all(z[0].imag == 0)
    assert z[1, 0] == np.conj(z[1, 1]) and z[1, 1].imag > 0
