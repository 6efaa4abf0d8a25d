"""Modal fit of a 1X Bode: known poles recovered, interval coverage by Monte-Carlo, the measured run-up."""
import numpy as np
import pytest

from service.diagnosis.bode.modal_fit import fit_modes, frf, select_modes

TRUE = [(27.6, 0.028), (29.7, 0.010)]  # [Hz], zeta: the RK-4 split's order of magnitude


def _synthetic(rng, sd=0.15e-6, n=240):
    rpm = np.linspace(1100, 2500, n)
    W = rpm * np.pi / 30
    wn = np.array([2 * np.pi * f for f, _ in TRUE])
    z = np.array([z for _, z in TRUE])
    H = 0.4e-6 - 0.3e-6j + (W / wn[0]) ** 2 * (0.02e-6 + 0.01e-6j)
    for a, w, zz in zip((1.0e-6 * np.exp(-1.2j), 0.25e-6 * np.exp(0.4j)), wn, z):
        H = H + a * W**2 / (w**2 - W**2 + 2j * zz * w * W)
    return W, H + sd * (rng.standard_normal(n) + 1j * rng.standard_normal(n)) / np.sqrt(2)


def test_known_poles_recovered_and_two_modes_chosen():
    W, H = _synthetic(np.random.default_rng(1))
    best, _ = select_modes(W, H, 3)
    assert len(best.modes) == 2
    for m, (f, z) in zip(best.modes, TRUE):
        assert m.f_ci_hz[0] - 0.05 < f < m.f_ci_hz[1] + 0.05
        assert abs(m.f_hz - f) / f < 0.005
        assert abs(m.zeta - z) / z < 0.25


def _coverage(n_trials, seed):
    rng = np.random.default_rng(seed)
    hit_z, hit_f = [], []
    for _ in range(n_trials):
        W, H = _synthetic(rng)
        m = fit_modes(W, H, 2).modes
        hit_z.append([lo <= z <= hi for mm, (_, z) in zip(m, TRUE) for lo, hi in [mm.zeta_ci]])
        hit_f.append([lo <= f <= hi for mm, (f, _) in zip(m, TRUE) for lo, hi in [mm.f_ci_hz]])
    return np.mean(hit_z, axis=0), np.mean(hit_f, axis=0)


def test_damping_interval_coverage_fast():
    """95 % intervals over 60 synthetic Bodes of known poles: a binomial 60 x 0.95 lies in 51..60
    with 99.9 % probability; an interval half as wide as it should be covers ~68 %."""
    cz, cf = _coverage(60, 7)
    assert np.all(cz >= 51 / 60), cz
    assert np.all(cf >= 51 / 60), cf


@pytest.mark.slow
def test_damping_interval_coverage_slow():
    n = 1000
    cz, cf = _coverage(n, 11)
    sd = np.sqrt(0.95 * 0.05 / n)
    assert np.all(np.abs(cz - 0.95) < 3.5 * sd), cz
    assert np.all(np.abs(cf - 0.95) < 3.5 * sd), cf


def test_frf_is_the_steady_state_fraction():
    p = np.array([np.log(100.0), np.log(0.05), 0, 0, 0, 0, 1.0, 0.0])
    W = np.array([50.0, 100.0, 150.0])
    assert np.allclose(frf(W, p), W**2 / (100.0**2 - W**2 + 2j * 0.05 * 100 * W))


def test_measured_first_critical_and_split(measured_bode):
    modes = measured_bode["modes"]["modes"]
    first = max(modes, key=lambda m: m["peak"])
    assert abs(first["rpm"] / 1665 - 1) < 0.01, first
    assert first["zeta_ci"][0] < first["zeta"] < first["zeta_ci"][1]
    # the split: at least one further pole within 1700-1850 rpm, its interval apart from the first's
    others = [m for m in modes if 1700 <= m["rpm"] <= 1850]
    assert others, modes
    assert all(m["rpm_ci"][0] > first["rpm_ci"][1] for m in others)


def test_interval_coverage_with_correlated_residuals():
    """AR(1) noise along speed (rho 0.6, like a measured run-up's residuals): the lag-1 inflation
    keeps the 95 % intervals at their level (>= 51 of 60; without it they would cover ~68 %)."""
    rng = np.random.default_rng(2)
    n, rho, hits = 240, 0.6, []
    for _ in range(60):
        W, H0 = _synthetic(rng, sd=0.0)
        w = (rng.standard_normal(n) + 1j * rng.standard_normal(n)) / np.sqrt(2) * 0.15e-6 * np.sqrt(1 - rho**2)
        e = np.zeros(n, complex)
        e[0] = w[0] / np.sqrt(1 - rho**2)
        for i in range(1, n):
            e[i] = rho * e[i - 1] + w[i]
        f = fit_modes(W, H0 + e, 2)
        hits.append([lo <= z <= hi for m, (_, z) in zip(f.modes, TRUE) for lo, hi in [m.zeta_ci]]
                    + [lo <= fq <= hi for m, (fq, _) in zip(f.modes, TRUE) for lo, hi in [m.f_ci_hz]])
    assert np.all(np.mean(hits, axis=0) >= 51 / 60), np.mean(hits, axis=0)


def test_modal_fit_along_a_sweep_recovers_the_pole():
    """A fast sweep (600 rpm/s) through one mode: the swept fit finds the mode, the steady one
    is biased upward by the passage."""
    from service.diagnosis.bode.sweep import oscillator_1x, sweep_grid

    rpm = [1040.0]
    while rpm[-1] < 2600:
        rpm.append(rpm[-1] + 600.0 * 60.0 / rpm[-1])
    rpm = np.array(rpm)
    g = sweep_grid(rpm)
    w, z = 2 * np.pi * 26.0, 0.012
    B = oscillator_1x(g, [w], [z])
    rng = np.random.default_rng(9)
    H = 1e-6 * (0.8 * B[0] + 0.3 * B[1]) + 0.3e-6 + 0.02e-6 * (rng.standard_normal(rpm.size) + 1j * rng.standard_normal(rpm.size))
    W = rpm * np.pi / 30
    swept = fit_modes(W, H, 1, sweep=g).modes[0]
    steady = fit_modes(W, H, 1).modes[0]
    assert swept.f_ci_hz[0] <= 26.0 <= swept.f_ci_hz[1] and swept.zeta_ci[0] <= z <= swept.zeta_ci[1]
    assert steady.f_hz > swept.f_hz
