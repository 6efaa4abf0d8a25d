"""Monte-Carlo calibration of the confidence ellipses (design.md section 2).

AR(2), true pole 44 Hz, zeta 0.05, fs 512 Hz. Trials are channels of one vectorised call, so 2000
trials of a 512-sample window or of a 10240-sample record under forgetting take well under a
second each. The 3-sigma ellipse should hold 1 - exp(-4.5) = 98.89 % of the trials; the acceptance
band is 98.0-99.5 %. The slow variant runs 20000 trials per case and checks a tighter band.
"""
import numpy as np
import pytest

from service.ident import IdentConfig, identify_arrays
from service.ident.poles import coverage_probability, fzeta_to_z, mahalanobis2, z_to_fzeta

from .simdata import ar2

FS, F0, ZETA0 = 512.0, 44.0, 0.05
Z0 = complex(fzeta_to_z(F0, ZETA0, FS))


def _coverage(rng, trials, n_windows, lam, sigma=3.0, N=512, harmonics=0, intercept=True):
    y = ar2(rng, (trials, N * n_windows), F0, ZETA0, FS)
    cfg = IdentConfig(order=2, forgetting=lam, sigma=sigma, intercept=intercept)
    state = None
    for w in range(n_windows):
        res, state = identify_arrays(y[:, w * N:(w + 1) * N], FS, config=cfg, state=state)
    assert res.ok.all()
    # the reported pole of each trial: the one with Im z > 0
    j = np.argmax(res.report, axis=1)
    assert res.report.sum(axis=1).max() == 1
    idx = np.arange(trials)
    z = res.z[idx, j]
    d2_z = mahalanobis2(np.array([Z0.real, Z0.imag]), np.stack([z.real, z.imag], -1), res.cov_z[idx, j])
    d2_fz = mahalanobis2(np.array([F0, ZETA0]), np.stack([res.f_hz[idx, j], res.zeta[idx, j]], -1),
                         res.cov_fz[idx, j])
    return np.mean(d2_z <= sigma**2), np.mean(d2_fz <= sigma**2)


def test_expected_mass():
    assert coverage_probability(3.0) == pytest.approx(1 - np.exp(-4.5), rel=1e-12)


@pytest.mark.parametrize("intercept", [True, False])
def test_coverage_single_window(intercept):
    cz, cfz = _coverage(np.random.default_rng(20260), 2000, 1, 1.0, intercept=intercept)
    assert 0.980 <= cz <= 0.995, cz
    assert 0.980 <= cfz <= 0.995, cfz


def test_coverage_long_record_forgetting():
    # 20 windows = 10240 samples, lambda = 0.99 per sample: memory ~100-200 samples, the estimate
    # at the end rests on the tail of the record only; the sandwich covariance must still be right
    cz, cfz = _coverage(np.random.default_rng(7), 2000, 20, 0.99)
    assert 0.980 <= cz <= 0.995, cz
    assert 0.980 <= cfz <= 0.995, cfz


def test_naive_covariance_under_forgetting_is_not_calibrated():
    """Why the sandwich: sigma^2 R^-1 alone (what textbook RLS reports as sigma^2 P) overstates the
    variance ~2x under forgetting, so its 3-sigma ellipse covers nearly every trial."""
    from service.ident import rls, solve
    from service.ident.poles import ar_roots, root_covariance

    rng = np.random.default_rng(3)
    y = ar2(rng, (2000, 512 * 10), F0, ZETA0, FS)
    st = rls.new_state(2000, 2, 1, 0.99)
    for w in range(10):
        rls.update(st, y[:, w * 512:(w + 1) * 512], np.ones((512, 1)))
    sol = solve.solve(st)
    A = st.R[:, :3, :3]
    naive = sol.sigma2[:, None, None] * np.linalg.inv(A)
    phi = sol.theta[:, :2]
    z = ar_roots(phi)[:, 1]
    for cov, lo, hi in ((sol.cov, 0.980, 0.995), (naive, 0.999, 1.0)):
        cz = root_covariance(z[:, None], phi, cov[:, :2, :2])[:, 0]
        d2 = mahalanobis2(np.array([Z0.real, Z0.imag]), np.stack([z.real, z.imag], -1), cz)
        assert lo <= np.mean(d2 <= 9.0) <= hi


def test_sigma_is_configurable():
    cz, _ = _coverage(np.random.default_rng(11), 2000, 1, 1.0, sigma=1.0)
    assert abs(cz - coverage_probability(1.0)) < 0.04   # 39.3 %


@pytest.mark.slow
@pytest.mark.parametrize("n_windows,lam", [(1, 1.0), (4, 1.0), (20, 0.99), (20, 0.995)])
def test_coverage_slow(n_windows, lam):
    covs = [_coverage(np.random.default_rng(1000 + k), 5000, n_windows, lam) for k in range(4)]
    cz = np.mean([c[0] for c in covs])
    cfz = np.mean([c[1] for c in covs])
    # 20000 trials: sd of the coverage is 0.074 %
    assert 0.9855 <= cz <= 0.9925, cz
    assert 0.9855 <= cfz <= 0.9925, cfz


def test_complex_whirl_coverage():
    """x + jy with a forward (44 Hz) and a backward (30 Hz) whirl pole: proper complex covariance."""
    from scipy.signal import lfilter

    rng = np.random.default_rng(5)
    zf = complex(fzeta_to_z(44.0, 0.05, FS))
    zb = complex(np.conj(fzeta_to_z(30.0, 0.08, FS)))
    a = np.poly([zf, zb])
    T, N = 2000, 512
    e = (rng.standard_normal((T, N + 500)) + 1j * rng.standard_normal((T, N + 500))) / np.sqrt(2)
    y = lfilter([1.0], a, e, axis=1)[:, 500:] * 1e-6
    res, _ = identify_arrays(y, FS, config=IdentConfig(order=2))
    assert res.ok.all() and res.report.all()   # both poles reported for a complex channel
    idx = np.arange(T)
    for zt in (zf, zb):
        j = np.argmin(np.abs(res.z - zt), axis=1)
        z = res.z[idx, j]
        assert np.all(np.sign(z.imag) == np.sign(zt.imag))   # forward stays forward
        d2 = mahalanobis2(np.array([zt.real, zt.imag]), np.stack([z.real, z.imag], -1), res.cov_z[idx, j])
        assert 0.980 <= np.mean(d2 <= 9.0) <= 0.995
    f, _ = z_to_fzeta(np.array([zf, zb]), FS)
    assert f == pytest.approx([44.0, 30.0])
