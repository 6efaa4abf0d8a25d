"""Defect-frequency extraction on synthetic impact trains whose repetition rate is known."""
from __future__ import annotations

import numpy as np
import pytest

from service.recognition.bearing import CATALOG
from service.recognition.envelope import (
    EnvelopeConfig,
    analyse_window,
    comb_rate,
    envelope_spectrum,
)
from service.recognition.features import identify

FS = 12000.0
SHAFT = 29.5  # Hz


def impact_train(rate_hz: float, seconds: float, *, resonance_hz: float, zeta: float, slip: float, snr_db: float,
                 shaft_mod: float = 0.0, seed: int = 0) -> np.ndarray:
    """Impacts at mean rate ``rate_hz`` with random slip (each interval varies by +-``slip``
    relative, uniform), each ringing a resonance (f, zeta); amplitude modulated by
    1 + shaft_mod cos(2 pi f_r t) (inner race through the load zone); white noise at ``snr_db``."""
    rng = np.random.default_rng(seed)
    n = int(seconds * FS)
    t_imp, t = [], rng.uniform(0, 1 / rate_hz)
    while t < seconds:
        t_imp.append(t)
        t += (1 / rate_hz) * (1 + rng.uniform(-slip, slip))
    wn = 2 * np.pi * resonance_hz
    tk = np.arange(int(0.02 * FS)) / FS
    pulse = np.exp(-zeta * wn * tk) * np.sin(wn * np.sqrt(1 - zeta**2) * tk)
    x = np.zeros(n + len(tk))
    for ti in t_imp:
        i = round(ti * FS)
        x[i:i + len(tk)] += (1 + shaft_mod * np.cos(2 * np.pi * SHAFT * ti)) * pulse
    x = x[:n]
    noise = rng.normal(size=n) * np.sqrt(np.mean(x**2) / 10 ** (snr_db / 10))
    return x + noise


def _analyse(x):
    (est,) = identify(x[None], FS, 12)
    f = np.array([p.f_hz for p in est.poles])
    z = np.array([p.zeta for p in est.poles])
    return analyse_window(x, FS, CATALOG["cwru-de-6205"].frequencies(SHAFT), f, z, EnvelopeConfig())


@pytest.mark.parametrize("family,offset,seed", [("bpfo", -0.015, 1), ("bpfo", 0.01, 2), ("bpfi", -0.012, 3),
                                                  ("bpfi", 0.018, 4)])
def test_defect_rate_within_one_percent_of_the_true_rate(family, offset, seed):
    """The true rate is the kinematic one shifted by ``offset`` (slip); impacts jitter by 5 %, the
    resonance is at 3.4 kHz, noise at -3 dB SNR; found rate within 1 % of the true rate, and the
    family stands out over the others."""
    nominal = CATALOG["cwru-de-6205"].frequencies(SHAFT)[family]
    true = nominal * (1 + offset)
    x = impact_train(true, 1.0, resonance_hz=3400.0, zeta=0.04, slip=0.05, snr_db=-3.0,
                     shaft_mod=0.6 if family == "bpfi" else 0.0, seed=seed)
    r = _analyse(x)
    assert r.rate_hz[family] == pytest.approx(true, rel=0.01)
    others = [k for k in ("bpfo", "bpfi", "bsf2") if k != family]
    assert all(r.prominence_db[family] > r.prominence_db[k] + 6 for k in others), r.prominence_db
    assert 2000 < 0.5 * (r.band[0] + r.band[1]) < 5000  # the analysed band is around the resonance
    if family == "bpfi":
        assert r.prominence_db["bpfi_sb"] > 6  # load-zone sidebands at +-f_r stand out


def test_comb_rate_is_finer_than_one_bin():
    """A pure periodic envelope line at a frequency between bins: the comb's parabola lands within
    a tenth of a bin."""
    n = 8192
    f_true = 107.37
    t = np.arange(n) / FS
    xb = (1 + 0.5 * np.cos(2 * np.pi * f_true * t) + 0.2 * np.cos(4 * np.pi * f_true * t)) * np.sin(2 * np.pi * 3000 * t)
    freq, spec = envelope_spectrum(xb, FS)
    df = freq[1]
    assert abs(comb_rate(freq, spec, 105.0, 0.05, 2) - f_true) < 0.1 * df


def test_noise_only_stands_out_nowhere():
    rng = np.random.default_rng(0)
    x = rng.normal(size=8192)
    r = _analyse(x)
    assert all(v < 8.0 for v in r.prominence_db.values()), r.prominence_db
