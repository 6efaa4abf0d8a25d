"""Order tracking per window (service.ident.synchronous): known answers, the sd's coverage, a speed
ramp, coloured noise, and two peers (numpy FFT over whole turns; scipy least squares)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import lstsq
from scipy.signal import lfilter

from service.ident.poles import fzeta_to_z
from service.ident.synchronous import lag_phase, synchronous, synchronous_batch

FS, N = 512.0, 512
T = np.arange(N) / FS


def signal(H1: complex, H2: complex, theta: np.ndarray, noise: float, rng) -> np.ndarray:
    return 4e-6 + np.real(H1 * np.exp(1j * theta)) + np.real(H2 * np.exp(2j * theta)) + noise * rng.standard_normal(
        theta.shape)


def test_phase_is_the_lag_of_the_peak_after_the_keyphasor():
    # x peaks 60 deg of shaft rotation after the pulse: phase lag 60 deg, amplitude 5 um
    theta = 2 * np.pi * 25.0 * T
    x = 5e-6 * np.cos(theta - np.radians(60.0))
    ov = synchronous(np.vstack([x, -x]), np.mod(theta, 2 * np.pi), FS)
    assert ov is not None
    assert ov.amp[0, 0] == pytest.approx(5e-6, rel=1e-9)
    assert np.degrees(ov.phase[0, 0]) == pytest.approx(60.0, abs=1e-6)
    assert np.degrees(ov.phase[1, 0]) == pytest.approx(240.0, abs=1e-6)  # the opposite probe sign: +180
    assert ov.amp[0, 1] < 1e-12 and ov.speed_rpm == pytest.approx(1500.0, rel=1e-9)
    assert lag_phase(ov.H[0, 0]) == pytest.approx(ov.phase[0, 0])


@pytest.mark.parametrize("f_rot", [5.3, 25.0, 37.7])
def test_noisy_sinusoids_recovered_within_their_sd_with_95_percent_coverage(f_rot):
    rng = np.random.default_rng(int(f_rot * 10))
    H = np.array([3e-6 * np.exp(-0.7j), 1e-6 * np.exp(-2.0j)])
    inside, inside_amp, inside_phase, ratio = [], [], [], []
    for _ in range(1000):
        theta = 2 * np.pi * f_rot * T + rng.uniform(0, 2 * np.pi)
        x = signal(H[0], H[1], theta, 1e-6, rng)
        ov = synchronous(x[None], np.mod(theta, 2 * np.pi), FS)
        err = ov.H[0] - H
        inside.append(np.abs(err.real) < 2 * ov.sd[0])
        inside_amp.append(np.abs(ov.amp[0] - np.abs(H)) < 2 * ov.amp_sd[0])
        dph = np.angle(np.exp(1j * (ov.phase[0] - lag_phase(H))))
        inside_phase.append(np.abs(dph) < 2 * ov.phase_sd[0])
        ratio.append(ov.sd[0] / np.sqrt(2 / N) / 1e-6)  # white noise: the OLS sd is sqrt(2 sigma^2 / n)
    for cov in (inside, inside_amp, inside_phase):
        c = np.mean(cov, axis=0)
        # the sd is estimated from ~16 PSD bins (a t-like spread): 93-95 % expected, not exactly 95 %
        assert np.all((c > 0.91) & (c < 0.975)), c
    assert np.allclose(np.mean(ratio, axis=0), 1.0, atol=0.05), np.mean(ratio, axis=0)


def test_speed_ramp_within_the_window_is_no_error():
    # 20 -> 30 Hz within one second: an FFT smears the 1X over 10 bins, the angle fit does not
    rng = np.random.default_rng(1)
    theta = 2 * np.pi * (20.0 * T + 0.5 * 10.0 * T**2)
    H1, H2 = 2e-6 * np.exp(-1.1j), 0.5e-6 * np.exp(-0.3j)
    ov = synchronous(signal(H1, H2, theta, 0.1e-6, rng)[None], np.mod(theta, 2 * np.pi), FS)
    for j, H in enumerate((H1, H2)):
        assert abs(ov.H[0, j] - H) < 4 * ov.sd[0, j], (ov.H[0, j], H, ov.sd[0, j])
        assert ov.sd[0, j] < 0.02e-6
    assert ov.speed_rpm == pytest.approx(25.0 * 60, rel=0.01)
    fft_bin = 2 * np.fft.rfft(signal(H1, H2, theta, 0.0, rng))[25] / N
    assert abs(fft_bin - H1) > 0.5 * abs(H1)  # the peer that assumes constant speed is far off


def test_coloured_noise_sd_follows_the_resonance_the_residual_variance_would_not():
    # a lightly damped free vibration at 28 Hz beside a 25 Hz 1X: the local PSD is many times the mean
    # (a resonance within 2 bins of the order is in the fit's notch and not seen: see the module doc)
    rng = np.random.default_rng(2)
    z = fzeta_to_z(28.0, 0.01, FS)
    a = np.real(np.poly([z, np.conj(z)]))
    errs, sds, ols = [], [], []
    for _ in range(600):
        theta = 2 * np.pi * 25.0 * T + rng.uniform(0, 2 * np.pi)
        e = lfilter([1.0], a, rng.standard_normal(N + 2000))[2000:] * 1e-8
        x = np.real(3e-6 * np.exp(1j * theta)) + e
        ov = synchronous(x[None], np.mod(theta, 2 * np.pi), FS)
        errs.append(ov.H[0, 0] - 3e-6)
        sds.append(ov.sd[0, 0])
        coef, *_ = np.linalg.lstsq(np.c_[np.ones(N), np.cos(theta), np.sin(theta)], x, rcond=None)
        r = x - np.c_[np.ones(N), np.cos(theta), np.sin(theta)] @ coef
        ols.append(np.sqrt(2 * r.var() / N))
    spread = np.sqrt(np.mean(np.abs(errs) ** 2) / 2)  # sd of Re (and of Im)
    # the local PSD is averaged over +-3 Hz (at least 16 bins), which holds the 28 Hz peak: on the safe
    # side (measured 1.47), never understated; the white-noise sd understates it (measured 0.45)
    assert 0.9 < np.median(sds) / spread < 1.8, (np.median(sds), spread)
    assert np.median(ols) / spread < 0.6


def test_fft_peer_over_an_integer_number_of_turns():
    # 25 Hz, 512 samples at 512 Hz: 25 whole turns, the 1X is FFT bin 25 and the 2X bin 50, exactly
    rng = np.random.default_rng(3)
    theta = 2 * np.pi * 25.0 * T
    x = signal(2e-6 * np.exp(-2.5j), 0.7e-6 * np.exp(0.4j), theta, 1e-6, rng)
    ov = synchronous(x[None], np.mod(theta, 2 * np.pi), FS)
    X = 2 * np.fft.rfft(x) / N
    assert ov.H[0, 0] == pytest.approx(X[25], abs=1e-15)
    assert ov.H[0, 1] == pytest.approx(X[50], abs=1e-15)


def test_scipy_peer_with_an_arbitrary_speed_profile_and_nan_gaps():
    rng = np.random.default_rng(4)
    theta = 2 * np.pi * (11.0 * T + 3.0 * np.sin(2 * np.pi * T))
    x = signal(1e-6, 2e-6j, theta, 0.3e-6, rng)
    y = signal(-1e-6, 0.5e-6, theta, 0.3e-6, rng)
    x[100:140] = np.nan
    ang = np.mod(theta, 2 * np.pi)
    ang[300:310] = np.nan
    ov = synchronous(np.vstack([x, y]), ang, FS)
    for c, s in enumerate((x, y)):
        keep = np.isfinite(s) & np.isfinite(ang)
        th = theta[keep]
        A = np.c_[np.ones(th.size), np.cos(th), np.sin(th), np.cos(2 * th), np.sin(2 * th)]
        coef = lstsq(A, s[keep])[0]
        assert ov.H[c] == pytest.approx(coef[1::2] - 1j * coef[2::2], abs=1e-15)
        assert ov.mean[c] == pytest.approx(coef[0], abs=1e-15)
    assert ov.valid.all()


def test_no_vectors_without_turns_and_no_order_above_aliasing():
    rng = np.random.default_rng(5)
    x = rng.standard_normal((2, N)) * 1e-6
    assert synchronous(x, np.full(N, np.nan), FS) is None                      # no keyphasor
    assert synchronous(x, np.mod(2 * np.pi * 1.0 * T, 2 * np.pi), FS) is None  # one turn (stopped shaft)
    ov = synchronous(x, np.mod(2 * np.pi * 150.0 * T, 2 * np.pi), FS)          # 2X at 300 Hz > 0.45 fs
    assert ov.valid[:, 0].all() and not ov.valid[:, 1].any() and (ov.H[:, 1] == 0).all()
    with pytest.raises(ValueError, match="angle has shape"):
        synchronous(x, np.zeros(N - 1), FS)


def test_the_batch_of_windows_equals_window_by_window():
    rng = np.random.default_rng(6)
    speeds = [0.5, 7.0, 25.0, 37.7, 150.0]  # 0.5 Hz: one turn, no vectors; 150 Hz: no 2X (aliasing)
    sig, ang = [], []
    for f in speeds:
        theta = 2 * np.pi * (f * T + 0.3 * T**2) + rng.uniform(0, 2 * np.pi)
        sig.append(np.vstack([signal(1e-6, 2e-6j, theta, 0.2e-6, rng), signal(-1e-6, 0.5e-6, theta, 0.2e-6, rng)]))
        ang.append(np.mod(theta, 2 * np.pi))
    bv = synchronous_batch(np.array(sig), np.array(ang), FS)
    assert bv.has.tolist() == [False, True, True, True, True]
    for b, (s, a) in enumerate(zip(sig, ang)):
        ov = synchronous(s, a, FS)
        if ov is None:
            assert not bv.valid[b].any()
            continue
        assert np.allclose(bv.H[b], ov.H, rtol=1e-9, atol=1e-18) and np.allclose(bv.sd[b], ov.sd, rtol=1e-9)
        assert (bv.valid[b] == ov.valid).all() and bv.speed_rpm[b] == pytest.approx(ov.speed_rpm, rel=1e-9)
    assert not bv.valid[4, :, 1].any()
    with pytest.raises(ValueError, match="finite"):
        synchronous_batch(np.full((1, 2, N), np.nan), np.zeros((1, N)), FS)
