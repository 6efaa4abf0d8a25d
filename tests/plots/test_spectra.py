"""Waterfall and live spectra against known answers: tone position, whirl direction, Parseval,
segment speed."""
from __future__ import annotations

import numpy as np
import pytest

from service.api.dashboard.live import whirl_spectrum_db
from service.plots.waterfall import spectrum_vs_speed

FS = 512.0


@pytest.mark.parametrize("direction", [1, -1])
def test_whirl_direction_sets_the_sign_of_the_peak(direction):
    t = np.arange(8192) / FS
    z = np.exp(1j * direction * 2 * np.pi * 37.0 * t)
    wf = spectrum_vs_speed(z, FS, nperseg=1024)
    peak = wf.freqs_hz[np.argmax(wf.psd.mean(0))]
    assert peak == pytest.approx(direction * 37.0, abs=FS / 1024)
    f, db = whirl_spectrum_db(z.real[:512], z.imag[:512], FS)
    assert f[np.argmax(db)] == pytest.approx(direction * 37.0, abs=1.0)


def test_psd_integrates_to_the_variance_parseval():
    rng = np.random.default_rng(2)
    sigma = 3e-6
    x = sigma * rng.standard_normal(512 * 200)
    wf = spectrum_vs_speed(x, FS, nperseg=512, overlap=0.5)
    df = wf.freqs_hz[1] - wf.freqs_hz[0]
    var = wf.psd.mean(0).sum() * df
    assert var == pytest.approx(sigma**2, rel=0.05)
    # and the dashboard's per-window spectrum agrees in level (two-sided, complex)
    z = x[:4096] + 1j * sigma * rng.standard_normal(4096)
    f, db = whirl_spectrum_db(z.real, z.imag, FS)
    assert np.sum(10 ** (db / 10)) * (f[1] - f[0]) == pytest.approx(2 * sigma**2, rel=0.15)


def test_segment_speed_is_the_mean_over_the_segment():
    n = 512 * 10
    rpm = np.linspace(0, 5000, n)
    wf = spectrum_vs_speed(np.random.default_rng(0).standard_normal(n), FS, rpm, nperseg=512, overlap=0.5)
    starts = np.arange(len(wf.speed_rpm)) * 256
    np.testing.assert_allclose(wf.speed_rpm, [rpm[s:s + 512].mean() for s in starts], rtol=1e-12)


def test_bad_waterfall_input_is_named():
    with pytest.raises(ValueError, match="shorter than one segment"):
        spectrum_vs_speed(np.zeros(100), FS, nperseg=512)
    with pytest.raises(ValueError, match="speed has shape"):
        spectrum_vs_speed(np.zeros(1024), FS, np.zeros(10))
