"""Batch estimators against statsmodels and spectrum on the same data (1e-8)."""
import warnings

import numpy as np
import pytest
import spectrum
import statsmodels.regression.linear_model as lm
from statsmodels.tsa.ar_model import AutoReg

from service.ident import batch
from service.ident.poles import ar_roots

from .simdata import ar2

TOL = 1e-8


@pytest.fixture(params=[2, 4, 8])
def order(request):
    return request.param


@pytest.fixture(scope="module")
def x():
    rng = np.random.default_rng(42)
    # two modes plus an offset, so demeaning matters
    y = ar2(rng, 1024, 44.0, 0.05, scale=1.0) + 0.5 * ar2(rng, 1024, 120.0, 0.02, scale=1.0) + 0.7
    return y


def _close(a, b):
    np.testing.assert_allclose(a, b, rtol=TOL, atol=TOL)


def test_burg(x, order):
    phi, s2 = batch.burg(x, order)
    ref, s2_ref = lm.burg(x, order)
    _close(phi, ref)
    _close(s2, s2_ref)
    a, _, _ = spectrum.arburg(x, order)           # no demeaning, a = -phi
    _close(batch.burg(x, order, demean=False)[0], -np.real(a))


@pytest.mark.parametrize("method", ["mle", "adjusted"])
def test_yule_walker(x, order, method):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        ref, sig = lm.yule_walker(x, order, method=method)
    phi, s2 = batch.yule_walker(x, order, method=method)
    _close(phi, ref)
    _close(s2, sig**2)
    if method == "mle":
        a, P, _ = spectrum.aryule(x, order)
        phi0, s20 = batch.yule_walker(x, order, demean=False)
        _close(phi0, -np.real(a))
        _close(s20, P)


def test_covariance(x, order):
    phi, s2 = batch.covariance(x, order)
    fit = AutoReg(x, order, trend="n").fit()
    _close(phi, fit.params)
    _close(s2, fit.sigma2)
    a, e = spectrum.arcovar(x, order)
    _close(phi, -np.real(a))
    _close(s2 * (x.size - order), e)            # spectrum reports the residual sum of squares
    f = batch.ar_fit(x, order, "covariance", demean=False)
    _close(f.cov, fit.cov_params())


def test_modified_covariance(x, order):
    phi, s2 = batch.modified_covariance(x, order)
    a, e = spectrum.modcovar(x, order)
    _close(phi, -np.real(a))
    _close(s2 * 2 * (x.size - order), e)


def test_batched_over_leading_axes(order):
    rng = np.random.default_rng(1)
    X = ar2(rng, (3, 2, 600), scale=1.0)
    for fn in (batch.burg, batch.yule_walker, batch.covariance, batch.modified_covariance):
        phi, s2 = fn(X, order)
        assert phi.shape == (3, 2, order) and s2.shape == (3, 2)
        p1, s1 = fn(X[2, 1], order)
        _close(phi[2, 1], p1)
        _close(s2[2, 1], s1)


@pytest.mark.parametrize("method", batch.METHODS)
def test_all_methods_find_the_pole(method):
    x = ar2(np.random.default_rng(3), 8192, 44.0, 0.05, scale=1.0)
    f = batch.ar_fit(x, 2, method)
    z = ar_roots(f.phi)
    from service.ident.poles import z_to_fzeta
    fz, ze = z_to_fzeta(z[z.imag > 0], 512.0)
    assert abs(fz[0] - 44.0) < 0.5 and abs(ze[0] - 0.05) < 0.01
    assert f.cov.shape == (2, 2) and np.all(np.linalg.eigvalsh(f.cov) > 0)


def test_bad_input():
    with pytest.raises(ValueError, match="too short"):
        batch.burg(np.ones(3), 4)
    with pytest.raises(ValueError, match="nan"):
        batch.covariance(np.r_[np.ones(10), np.nan], 2)
    with pytest.raises(ValueError, match="order"):
        batch.yule_walker(np.ones(10), 0)
