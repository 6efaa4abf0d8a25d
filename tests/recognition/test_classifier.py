"""Gaussian reference classes and nearest-class assignment."""
from __future__ import annotations

import numpy as np
import pytest

from service.alarms.classes import dump_classes, load_classes
from service.recognition.classifier import gaussian, predict_record, predict_windows, spec_of, train_classes
from service.recognition.features import FeatureSpec, WindowFeatures

SPEC = FeatureSpec("test", order=4, window=64, centres=(100.0, 300.0))


def test_gaussian_without_shrinkage_is_the_sample_covariance():
    x = np.random.default_rng(0).normal(size=(50, 4)) @ np.array([[1, 0.5, 0, 0], [0, 2, 0, 0], [0, 0, 3, 1], [0, 0, 0, 0.1]])
    m, c = gaussian(x, shrink=False)
    assert m == pytest.approx(x.mean(0)) and c == pytest.approx(np.cov(x.T), rel=1e-6, abs=1e-9)
    _, cs = gaussian(x)
    assert np.diag(cs) == pytest.approx(np.diag(np.cov(x.T)))  # shrinkage keeps the variances
    assert np.all(np.linalg.eigvalsh(cs) > 0)
    with pytest.raises(ValueError, match="at least 2"):
        gaussian(x[:1])


def _cloud(label, mean, n, rng, sd=(2.0, 0.005, 3.0, 0.005)):
    x = rng.normal(mean, sd, size=(n, 4))
    cov = np.repeat(np.diag(np.square(sd) * 0.01)[None], n, 0)
    return WindowFeatures(label, label, x, cov, [])


def test_classes_isolate_synthetic_clouds_and_load_in_the_alarm_engine(tmp_path):
    rng = np.random.default_rng(3)
    means = {"healthy": [100, 0.02, 300, 0.03], "rub": [110, 0.02, 300, 0.03], "loose": [100, 0.045, 300, 0.03]}
    train = [_cloud(k, m, 80, rng) for k, m in means.items()]
    classes = train_classes(train, SPEC, note="synthetic")
    assert [c.name for c in classes] == sorted(means) and all(c.n == 80 for c in classes)
    dump_classes(classes, tmp_path / "classes.json")
    loaded = load_classes(tmp_path / "classes.json")
    assert loaded == classes and spec_of(loaded) == SPEC
    for k, m in means.items():
        test = _cloud(k, m, 40, rng)
        acc = np.mean(np.array(predict_windows(test, loaded)) == k)
        assert acc > 0.95  # classes 5 sd apart: Bayes error ~1 %
        assert predict_record(test, loaded)[0] == k


def test_training_needs_two_classes():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="two classes"):
        train_classes([_cloud("a", [1, 0.1, 2, 0.1], 10, rng)], SPEC)


def test_trained_cwru_classes_carry_the_recipe_they_were_trained_with(cwru_records):
    from service.recognition.evaluate import cwru_split
    from service.recognition.pipeline import default_spec, fit_spec, train

    recs = cwru_split(cwru_records, 0)
    classes, _ = train(recs, "cwru", max_windows=5)
    assert spec_of(classes) == fit_spec(recs, default_spec("cwru"), 5)
    assert len(spec_of(classes).centres) == 6 and all(len(c.source) <= 256 for c in classes)
