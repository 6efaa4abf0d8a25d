"""Pole features against signals whose poles are known."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from schemas.classes import parse_feature
from schemas.poles import Pole
from service.ident.poles import fzeta_to_z
from service.recognition.data import Record
from service.recognition.features import FeatureSpec, learn_centres, record_features, slot_poles


def two_modes(n: int, fs: float, modes, seed: int = 0) -> np.ndarray:
    """An AR(2 m) process: white noise through 1/A(z) with poles at the given (f [Hz], zeta)."""
    rng = np.random.default_rng(seed)
    z = [fzeta_to_z(f, zeta, fs) for f, zeta in modes]
    a = np.real(np.poly(z + [np.conj(v) for v in z]))
    return signal.lfilter([1.0], a, rng.normal(size=n))


def test_slots_recover_known_poles():
    fs, modes = 1000.0, [(60.0, 0.02), (210.0, 0.03)]
    rec = Record("synthetic", "a", two_modes(60_000, fs, modes), fs, shaft_hz=10.0)
    spec = FeatureSpec("test", order=4, window=4000, centres=(50.0, 250.0))
    wf = record_features(rec, spec)
    assert wf.x.shape == (15, 4) and wf.cov.shape == (15, 4, 4)
    f0, z0, f1, z1 = wf.x.mean(0)
    assert f0 == pytest.approx(60.0, abs=0.5) and f1 == pytest.approx(210.0, abs=1.5)
    assert z0 == pytest.approx(0.02, abs=0.006) and z1 == pytest.approx(0.03, abs=0.006)
    # the pole covariance the identifier reports matches the scatter over windows (factor 2)
    sd_pred = np.sqrt(np.mean(wf.cov[:, 0, 0]))
    assert 0.5 < wf.x[:, 0].std(ddof=1) / sd_pred < 2.0


def test_slots_follow_the_shaft_in_orders():
    fs = 512.0
    rec = Record("s", "a", two_modes(30_000, fs, [(40.0, 0.02)]), fs, shaft_hz=20.0)
    spec = FeatureSpec("test", order=2, window=3000, centres=(2.0,), unit="x")
    assert spec.centres_hz(20.0) == pytest.approx([40.0])
    wf = record_features(rec, spec)
    assert wf.x[:, 0].mean() == pytest.approx(40.0, abs=0.5)


def _pole(f: float, zeta: float, cov=((1.0, 0.0), (0.0, 1e-4))) -> Pole:
    return Pole(mode=9, f_hz=f, zeta=zeta, re=0.0, im=0.0, f_sd=1.0, zeta_sd=0.01, cov_z=[[0, 0], [0, 0]],
                cov_fz=[list(r) for r in cov])


def test_least_damped_pole_wins_its_slot_and_empty_slots_take_the_nearest():
    poles = [_pole(90.0, 0.10), _pole(110.0, 0.02), _pole(130.0, 0.05), _pole(1000.0, 0.3),
             _pole(105.0, 0.001, cov=((np.inf, 0.0), (0.0, 1.0)))]  # no finite covariance: skipped
    out = slot_poles(poles, np.array([100.0, 400.0, 900.0]))
    assert [(p.mode, p.f_hz) for p in out.values()] == [(0, 110.0), (1, 130.0), (2, 1000.0)]
    assert slot_poles([], np.array([1.0])) is None


def test_feature_names_are_the_alarm_engines_and_the_spec_round_trips():
    spec = FeatureSpec("cwru", order=12, window=2048, centres=(571.5, 1354.25, 2338.0), channel="de")
    assert spec.features == ["f_hz@0", "zeta@0", "f_hz@1", "zeta@1", "f_hz@2", "zeta@2"]
    assert [parse_feature(f) for f in spec.features][:2] == [("f_hz", 0), ("zeta", 0)]
    src = spec.to_source("cwru load 0")
    assert len(src) <= 256 and FeatureSpec.from_source(src) == spec
    with pytest.raises(ValueError, match="not written"):
        FeatureSpec.from_source("sim:rub")


def test_learn_centres_finds_clusters():
    rng = np.random.default_rng(1)
    f = np.concatenate([rng.normal(500, 10, 200), rng.normal(2000, 30, 200), rng.normal(4000, 20, 100)])
    c = learn_centres(f, 3)
    assert c == pytest.approx((500, 2000, 4000), abs=10)


# Yule-Walker is left out on purpose: its windowed autocovariance biases light damping upward.
@pytest.mark.parametrize("method", ["burg", "modified_covariance", "covariance"])
def test_batch_estimators_give_the_same_poles(method):
    fs, modes = 1000.0, [(60.0, 0.02), (210.0, 0.03)]
    rec = Record("synthetic", "a", two_modes(40_000, fs, modes, seed=2), fs, shaft_hz=10.0)
    ls = record_features(rec, FeatureSpec("t", order=4, window=4000, centres=(50.0, 250.0)))
    other = record_features(rec, FeatureSpec("t", order=4, window=4000, centres=(50.0, 250.0), method=method))
    sd = np.sqrt(np.diagonal(ls.cov, axis1=1, axis2=2)).mean(0)
    assert np.all(np.abs(other.x.mean(0) - ls.x.mean(0)) < sd)  # within one pole standard deviation
    assert np.diagonal(other.cov, axis1=1, axis2=2).mean(0) == pytest.approx(np.diagonal(ls.cov, axis1=1, axis2=2).mean(0),
                                                                             rel=0.5)
    spec = FeatureSpec("t", order=4, window=4000, centres=(50.0,), method=method)
    assert FeatureSpec.from_source(spec.to_source()) == spec
