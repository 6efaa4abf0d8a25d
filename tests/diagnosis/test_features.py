"""Feature definitions against known answers: order tracking, keyphasor angle, free-mode poles."""
import numpy as np

from service.diagnosis.features import angle_from_key, extract, make_bands
from service.diagnosis.hidden import speed_profile
from service.diagnosis.reduced import Reduced, simulate
from service.diagnosis.score import error, residuals, split

FS = 512.0


def _ramp(duration=40.0, rpm=6000.0):
    t = np.arange(int(duration * FS)) / FS
    om = speed_profile(t, rpm, duration)
    phi = np.concatenate(([0.0], np.cumsum(0.5 * (om[1:] + om[:-1])) / FS))
    return t, om, phi


def test_order_tracking_recovers_known_1x_2x():
    t, om, phi = _ramp()
    rng = np.random.default_rng(3)
    h1, h2 = 5e-6 * np.exp(0.7j), 1.5e-6 * np.exp(-2.0j)
    sd = 0.3e-6
    x = np.real(h1 * np.exp(1j * phi)) + np.real(h2 * np.exp(2j * phi)) + 2e-6 + sd * rng.standard_normal(t.size)
    y = np.real(1j * h1 * np.exp(1j * phi)) + sd * rng.standard_normal(t.size)
    F = extract(t, x, y, phi, om)
    ok = np.isfinite(F.H[0, 1])
    # errors within 4 standard deviations of the stated sd (white noise: the sd formula is exact)
    assert np.all(np.abs(F.H[0, 0] - h1) < 4 * np.sqrt(2) * F.H_sd[0, 0])
    assert np.all(np.abs(F.H[0, 1, ok] - h2) < 4 * np.sqrt(2) * F.H_sd[0, 1, ok])
    assert np.all(np.abs(F.H[1, 0] - 1j * h1) < 4 * np.sqrt(2) * F.H_sd[1, 0])
    # the stated sd is the real one: within 30 % of the scatter
    scatter = np.std(np.real(F.H[0, 0] - h1))
    assert 0.7 < scatter / np.median(F.H_sd[0, 0]) < 1.3
    # aliased orders are reported missing, not made up
    assert np.all(np.isnan(F.H[0, 2][3 * F.f_rot > 0.45 * FS]))


def test_keyphasor_angle_matches_true_angle():
    t, om, phi = _ramp()
    turns = np.floor(phi / (2 * np.pi))
    key = np.concatenate(([0.0], (np.diff(turns) > 0).astype(float)))
    ang, spd = angle_from_key(t, key)
    ok = np.isfinite(ang) & (om > 2 * np.pi * 10)
    # the angle is known up to the mark: compare modulo 2 pi, after the first pulse
    err = np.angle(np.exp(1j * (ang[ok] - phi[ok])))
    # a pulse is only known to the sample: at most about half a sample of shaft angle off
    half_sample = np.pi * om[ok] / (2 * np.pi) / FS
    assert np.quantile(np.abs(err) - half_sample, 0.99) < 0.05
    assert np.median(np.abs(err)) < 0.1
    assert np.median(np.abs(spd[ok] - om[ok]) / om[ok]) < 0.01


def test_free_mode_pole_per_direction():
    t, om, phi = _ramp()
    m = Reduced(f0=40.0, zeta=0.02, ecc=1e-6, force_noise=0.5, sensor_noise=1e-8, aniso=0.05)
    x, y = simulate(m, phi, om, FS, seed=5)
    F = extract(t, x, y, phi, om)
    fx = 40.0 * np.sqrt(1.05)  # f = |s| / 2 pi: the undamped natural frequency
    fy = 40.0 * np.sqrt(0.95)
    assert abs(np.nanmedian(F.f[0]) - fx) < 0.5
    assert abs(np.nanmedian(F.f[1]) - fy) < 0.5
    assert np.nanmedian(F.f[0]) - np.nanmedian(F.f[1]) > 1.5  # the split shows
    assert 0.01 < np.nanmedian(F.zeta[0]) < 0.035


def test_error_is_small_for_same_model_other_noise_and_large_for_a_fault():
    t, om, phi = _ramp()
    m = Reduced(f0=40.0, zeta=0.02, ecc=2e-6, force_noise=0.3, sensor_noise=2e-8)
    bands = make_bands(t, om)
    feats = [extract(t, *simulate(mm, phi, om, FS, seed=s), phi, om, bands)
             for mm, s in ((m, 1), (m, 2), (m.with_(aniso=0.08), 2))]
    fit, held = split(len(bands))
    same = error(residuals(feats[0], feats[1]), held)
    fault = error(residuals(feats[0], feats[2]), held)
    assert same < 2.0
    assert fault > 1.5 * same
    # the family that carries the split: far beyond its noise level
    f_same = error(residuals(feats[0], feats[1]), held, ("f",))
    f_fault = error(residuals(feats[0], feats[2]), held, ("f",))
    assert f_same < 2.0 and f_fault > 5 * f_same


def test_centreline_shift_only_for_a_one_sided_support():
    # a vertical joint that opens at y > 0 pushes the mean position up while the orbit is large
    # (at the critical speed); the linear rotor, anisotropic or not, keeps its centre
    t, om, phi = _ramp()
    base = Reduced(f0=40.0, zeta=0.02, ecc=5e-6, force_noise=0.1, sensor_noise=2e-8)
    bands = make_bands(t, om)
    lin = extract(t, *simulate(base.with_(aniso=0.08), phi, om, FS, seed=1), phi, om, bands)
    loose = extract(t, *simulate(base.with_(loose_s=0.5, loose_gap=0.0), phi, om, FS, seed=1), phi, om, bands)
    assert np.nanmax(np.abs(lin.dc) / lin.dc_sd) < 4            # within its noise
    assert np.nanmax(np.abs(loose.dc[1]) / loose.dc_sd[1]) > 5   # beyond it
    assert np.nanmax(np.abs(loose.dc[1])) > 20 * np.nanmax(np.abs(lin.dc))
    # up, not down, and in y only
    assert loose.dc[1, np.nanargmax(np.abs(loose.dc[1]))] > 0
    assert np.nanmax(np.abs(loose.dc[0]) / loose.dc_sd[0]) < 4


def test_realisation_scales_make_a_same_model_residual_unit_sized():
    # two noise realisations of one lightly damped model: with the measured spread as yardstick the
    # noise-driven families score like standard normal residuals (rho of N(0, 1) has mean ~0.85),
    # while the analytic sd alone calls the same model wrong
    from service.diagnosis.score import realisation_scales

    t, om, phi = _ramp()
    m = Reduced(f0=40.0, zeta=0.006, ecc=2e-6, force_noise=0.05, sensor_noise=2e-8)
    bands = make_bands(t, om)
    a, b, c, d = (extract(t, *simulate(m, phi, om, FS, seed=s), phi, om, bands) for s in (1, 2, 3, 4))
    fams = ("noise", "nl")
    plain = error(residuals(a, b), None, fams)
    a.scales = realisation_scales(c, d)   # the spread is measured on other realisations
    scaled = error(residuals(a, b), None, fams)
    assert set(a.scales) >= {"noise", "nl", "f", "zeta"}
    assert plain > 2.0
    assert 0.4 < scaled < 1.6
    # and a real change of the noise-driven response (twice the force noise) still stands out
    e = extract(t, *simulate(m.with_(force_noise=0.1), phi, om, FS, seed=2), phi, om, bands)
    assert error(residuals(a, e), None, ("noise",)) > 2.5 * error(residuals(a, b), None, ("noise",))


def test_per_band_spread_is_local_and_widens_only_there():
    from dataclasses import replace

    from service.diagnosis.score import realisation_scales

    t, om, phi = _ramp()
    m = Reduced(f0=40.0, zeta=0.02, ecc=2e-6, force_noise=0.3, sensor_noise=2e-8)
    bands = make_bands(t, om)
    a = extract(t, *simulate(m, phi, om, FS, seed=1), phi, om, bands)
    B = a.f.shape[1]
    f0 = np.full((2, B), 40.0)
    f1 = f0.copy()
    f1[0, 5] += 3.0                                  # one scattered band in x
    loc = realisation_scales(replace(a, f=f0), replace(a, f=f1), per_band=True)["f"]
    assert loc.shape == (2, B)
    np.testing.assert_allclose(loc[0, 4:7], np.sqrt(9.0 / 3))   # rms over the band and its neighbours
    assert np.all(loc[0, :4] == 0) and np.all(loc[0, 7:] == 0) and np.all(loc[1] == 0)
    # as a yardstick it shrinks the residual in those bands only
    meas = replace(a, f=f0 + 2.0)
    plain = residuals(meas, replace(a, f=f0))["f"]
    wide = residuals(meas, replace(a, f=f0), {"f": loc})["f"]
    assert np.all(np.abs(wide[0, 4:7]) < np.abs(plain[0, 4:7]))
    np.testing.assert_allclose(wide[0, :4], plain[0, :4])
    np.testing.assert_allclose(wide[1], plain[1])



def _ar4(poles, fs, n, rng):
    """White noise through two resonances in series: an exact AR(4) process with roots at
    ``poles`` = ((f [Hz], zeta), (f, zeta))."""
    from scipy.signal import lfilter

    den = np.array([1.0])
    for f_hz, zeta in poles:
        w = 2 * np.pi * f_hz / fs
        r = np.exp(-zeta * w)
        den = np.convolve(den, [1.0, -2 * r * np.cos(w * np.sqrt(1 - zeta**2)), r * r])
    return lfilter([1.0], den, rng.standard_normal(n))


def test_a_root_whose_band_holds_the_1x_is_not_taken_for_the_free_mode():
    """What the order fit leaves of a 1X whose amplitude changes within the band looks like a broad
    root near 1X (here 6 % above it, zeta 0.08). The free mode is the more damped 43 Hz root; the
    old rule (a harmonic within 2 % of f) took the 1X root."""
    from service.diagnosis.features import _poles

    fs, n, fr = 512.0, 4096, np.full(6, 100.0)
    rng = np.random.default_rng(5)
    resid = np.array([[_ar4(((43.0, 0.15), (106.0, 0.08)), fs, n, rng) for _ in fr] for _ in range(2)])
    f, _, zeta, _ = _poles(resid, fs, fr, order=4)
    assert np.all(np.abs(f - 43.0) < 1.5) and np.all(np.abs(zeta - 0.15) < 0.05), (f, zeta)
    # the same record at 70 Hz running speed: no order near either root, the lighter-damped one wins
    f2, _, _, _ = _poles(resid, fs, np.full(6, 70.0), order=4)
    assert np.all(np.abs(f2 - 106.0) < 3.0), f2
    # and at 10.4 Hz the 4X (41.6 Hz, 3 % off; not an order the fit removes) does not hide the
    # 43 Hz root: with the 106 Hz root gone, 43 Hz is found
    only = np.array([[_ar4(((43.0, 0.15), (200.0, 0.4)), fs, n, rng) for _ in fr] for _ in range(2)])
    f3, _, _, _ = _poles(only, fs, np.full(6, 10.4), order=4)
    assert np.all(np.abs(f3 - 43.0) < 1.5), f3
