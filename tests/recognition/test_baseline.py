"""Baseline features against closed-form answers."""
from __future__ import annotations

import numpy as np
import pytest

from service.recognition.baseline import CWRU_DE_BEARING, KnnBaseline, defect_orders, envelope_features, stat_features


def test_defect_orders_match_the_cwru_published_table():
    # the data centre's table for the 6205-2RS JEM drive-end bearing (x shaft speed)
    o = defect_orders(**CWRU_DE_BEARING)
    assert o["bpfi"] == pytest.approx(5.4152, abs=2e-3)
    assert o["bpfo"] == pytest.approx(3.5848, abs=2e-3)
    assert o["ftf"] == pytest.approx(0.39828, abs=2e-4)
    assert 2 * o["bsf"] == pytest.approx(4.7135, abs=2e-3)


def test_stat_features_of_a_sine():
    t = np.arange(12000) / 12000.0
    rms, kurt, crest = stat_features(3.0 * np.sin(2 * np.pi * 50 * t))[0]
    assert rms == pytest.approx(3 / np.sqrt(2), rel=1e-3)
    assert kurt == pytest.approx(-1.5, abs=1e-2)
    assert crest == pytest.approx(np.sqrt(2), rel=1e-3)


def test_envelope_peak_sits_at_the_impact_rate():
    fs, fr, n = 12000.0, 29.95, 8192
    bpfo = fr * defect_orders(**CWRU_DE_BEARING)["bpfo"]
    t = np.arange(n) / fs
    rng = np.random.default_rng(0)
    # impacts at BPFO ringing a 3 kHz resonance, in noise
    x = 0.2 * rng.normal(size=n)
    for t0 in np.arange(0.002, t[-1], 1 / bpfo):
        m = t >= t0
        x[m] += np.exp(-800 * (t[m] - t0)) * np.sin(2 * np.pi * 3000 * (t[m] - t0))
    feats = envelope_features(x[None], fs, fr)[0]
    assert np.argmax(feats) == 0 and feats[0] > 15.0  # BPFO line well above the median level
    assert np.max(envelope_features(rng.normal(size=(1, n)), fs, fr)) < 15.0
    with pytest.raises(ValueError, match="envelope band"):
        envelope_features(x[None], 2000.0, fr)


def test_knn_separates_two_blobs():
    rng = np.random.default_rng(0)
    x = np.vstack([rng.normal(0, 1, (30, 3)), rng.normal(5, 1, (30, 3))])
    y = ["a"] * 30 + ["b"] * 30
    assert KnnBaseline().fit(x, y).predict([[0, 0, 0], [5, 5, 5]]) == ["a", "b"]
