"""Recursive (windowed sufficient statistics) == exact exponentially weighted least squares."""
import numpy as np
import pytest

from service.ident import IdentConfig, identify_arrays, rls, solve

from .simdata import rotor_record


def _exact_ewls(y, x, p, lam):
    """Direct weighted least squares on the full design over the whole record (QR, no recursion):
    rows t = p..n-1, weight lam^(n-1-t); returns theta, sandwich covariance."""
    n = y.size
    Phi = np.column_stack([y[p - k:n - k] for k in range(1, p + 1)] + [x[p:]])
    tgt = y[p:]
    w = lam ** np.arange(n - p - 1, -1, -1, dtype=float)
    sw = np.sqrt(w)
    theta, *_ = np.linalg.lstsq(Phi * sw[:, None], tgt * sw, rcond=None)
    A = Phi.T @ (Phi * w[:, None])
    A2 = Phi.T @ (Phi * (w * w)[:, None])
    Ai = np.linalg.inv(A)
    res = tgt - Phi @ theta
    dof = w.sum() - np.trace(Ai @ A2)
    s2 = (w * res**2).sum() / dof
    return theta, s2 * Ai @ A2 @ Ai


# (lagged harmonic regressors are left out here: nearly collinear unless the speed sweeps widely
#  within the memory, so their normal equations are ill-conditioned and no 1e-9 claim holds)
@pytest.mark.parametrize("lam,harmonics,lags", [(0.9995, 2, 0), (1.0, 0, 0), (1.0, 2, 0)])
def test_recursive_equals_exact_after_1e6_samples(lam, harmonics, lags):
    n, N = 2**20, 2048   # 1,048,576 samples in 512 windows
    # lagged harmonics are collinear at constant speed: that case runs through a slow ramp
    rec = rotor_record(np.random.default_rng(8), n, rpm=1500.0, rpm_end=1700.0 if lags else None,
                       unbalance=2.0, harmonic2=0.5)
    y, angle = rec["x"] / 1e-6, rec["angle"]   # in um: keeps the exact solve well scaled
    cfg = IdentConfig(order=2, harmonics=harmonics, forgetting=lam, harmonic_lags=lags)
    state = None
    for w in range(n // N):
        s = slice(w * N, (w + 1) * N)
        res, state = identify_arrays(y[None, s], 512.0, angle=angle[s] if harmonics else None,
                                     config=cfg, state=state)
    x = rls.exogenous(angle, n, harmonics, True, lags=lags)
    theta, cov = _exact_ewls(y, x, 2, lam)
    np.testing.assert_allclose(res.theta[0], theta, rtol=1e-9, atol=1e-12 * np.abs(theta).max())
    np.testing.assert_allclose(res.cov_theta[0], cov, rtol=1e-9, atol=1e-9 * np.abs(cov).max())


def test_kernel_equals_numpy_path():
    rng = np.random.default_rng(0)
    C, N, p, E = 7, 300, 3, 5
    x = rng.standard_normal((N, E))
    a, b = rls.new_state(C, p, E, 0.98), rls.new_state(C, p, E, 0.98)
    good = np.array([1, 1, 0, 1, 1, 1, 1], bool)
    for k in range(4):
        y = rng.standard_normal((C, N))
        row_ok = rng.random(N) > 0.1 if k == 2 else None
        rls.update(a, y, x, good=good if k == 1 else None, row_ok=row_ok, use_kernel=True)
        rls.update(b, y, x, good=good if k == 1 else None, row_ok=row_ok, use_kernel=False)
    np.testing.assert_allclose(a.R, b.R, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a.R2, b.R2, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(a.rows, b.rows)
    np.testing.assert_allclose(a.sw, b.sw)


def test_window_split_does_not_matter():
    """The statistics are exact: 512-sample windows, 100-sample windows and one block agree."""
    rng = np.random.default_rng(2)
    y = rng.standard_normal((3, 3000))
    out = []
    for N in (3000, 512, 100, 7):
        st = rls.new_state(3, 4, 1, 0.997)
        for s in range(0, 3000, N):
            rls.update(st, y[:, s:s + N], np.ones((min(N, 3000 - s), 1)))
        out.append(solve.solve(st))
    for o in out[1:]:
        np.testing.assert_allclose(o.theta, out[0].theta, rtol=1e-10)
        np.testing.assert_allclose(o.cov, out[0].cov, rtol=1e-9)


def _long_run(n_total, lam):
    N, C = 4096, 4
    rng = np.random.default_rng(1)
    from scipy.signal import lfilter

    from .simdata import ar2_coefficients
    a1, a2 = ar2_coefficients(44.0, 0.05, 512.0)
    zi = np.zeros((C, 2))
    cfg = IdentConfig(order=2, forgetting=lam)
    state = None
    worst = 0.0
    for _ in range(n_total // N):
        e = rng.standard_normal((C, N))
        yw, zi = lfilter([1.0], [1.0, -a1, -a2], e, axis=1, zi=zi)
        res, state = identify_arrays(yw * 1e-6, 512.0, config=cfg, state=state)
        assert res.ok.all()
        worst = max(worst, float(np.abs(res.f_hz[res.report] - 44.0).max()))
    assert np.isfinite(res.cov_z).all()
    assert np.all(np.linalg.eigvalsh(res.cov_theta) > 0)
    return worst, res


def test_no_divergence_1e6():
    worst, res = _long_run(2**20, 0.999)
    assert worst < 5.0   # memory ~1000-2000 samples: f_sd ~0.4 Hz, never drifting off


@pytest.mark.slow
def test_no_divergence_1e7():
    worst, res = _long_run(10_002_432, 0.999)
    assert worst < 5.0
    worst, res = _long_run(10_002_432, 1.0)   # growing sums, no forgetting
    assert np.abs(res.f_hz[res.report] - 44.0).max() < 0.05
