"""Reference classes: Mahalanobis distance against scipy and chi-square, GMM learning, isolation."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats
from scipy.spatial.distance import mahalanobis

from schemas.classes import ReferenceClass, parse_feature
from schemas.poles import Pole
from service.alarms.classes import (
    dump_classes,
    learn_classes,
    load_classes,
    mahalanobis2,
    nearest_class,
    observation,
)

HEALTHY = ReferenceClass(name="healthy", features=["f_hz", "zeta"], mean=[44.0, 0.05],
                         cov=[[0.3, 0.002], [0.002, 1e-4]], n=500, source="test")


def test_mahalanobis_matches_scipy():
    c_obs = np.array([[0.1, 0.0], [0.0, 4e-5]])
    x = [45.1, 0.041]
    vi = np.linalg.inv(np.array(HEALTHY.cov) + c_obs)
    assert mahalanobis2(x, c_obs, HEALTHY) == pytest.approx(mahalanobis(x, HEALTHY.mean, vi) ** 2, rel=1e-12)
    assert mahalanobis2(HEALTHY.mean, None, HEALTHY) == 0.0


def test_distance_of_class_members_is_chi_square():
    """x ~ N(m, C_class) observed with noise ~ N(0, C_obs): d^2 ~ chi^2(k)."""
    rng = np.random.default_rng(7)
    c_obs = np.array([[0.1, 0.0], [0.0, 4e-5]])
    x = rng.multivariate_normal(HEALTHY.mean, np.array(HEALTHY.cov) + c_obs, size=4000)
    d2 = np.array([mahalanobis2(v, c_obs, HEALTHY) for v in x])
    assert stats.kstest(d2, stats.chi2(df=2).cdf).pvalue > 1e-3
    assert np.mean(d2 > stats.chi2(2).ppf(0.99)) == pytest.approx(0.01, abs=0.006)


def test_singular_sum_uses_the_pseudo_inverse():
    flat = ReferenceClass(name="flat", features=["f_hz", "zeta"], mean=[44.0, 0.05], cov=[[1.0, 0], [0, 0]], n=3,
                          source="")
    assert mahalanobis2([46.0, 0.05], None, flat) == pytest.approx(4.0)


def test_nearest_class_isolates_the_fault_by_name():
    rng = np.random.default_rng(3)
    classes = [HEALTHY,
               ReferenceClass(name="rub", features=["f_hz", "zeta"], mean=[46.0, 0.035], cov=[[0.3, 0], [0, 1e-4]], n=90,
                              source=""),
               ReferenceClass(name="oil_whirl", features=["f_hz", "zeta"], mean=[42.5, 0.015], cov=[[0.3, 0], [0, 1e-4]],
                              n=90, source="")]
    right = 0
    for _ in range(300):
        x = rng.multivariate_normal(classes[1].mean, classes[1].cov)
        a = nearest_class(x, None, classes)
        right += a.name == "rub"
        assert a.d2 == min(a.d2_all.values())
    assert right / 300 > 0.95
    other = ReferenceClass(name="z", features=["re", "im"], mean=[0, 0], cov=[[1, 0], [0, 1]], n=1, source="")
    with pytest.raises(ValueError, match="different features"):
        nearest_class([0, 0], None, [HEALTHY, other])


def test_gmm_recovers_two_clusters_ordered_by_weight():
    rng = np.random.default_rng(11)
    a = rng.multivariate_normal([44.0, 0.05], [[0.2, 0.0], [0.0, 4e-5]], size=1500)
    b = rng.multivariate_normal([47.0, 0.02], [[0.1, 0.0], [0.0, 1e-5]], size=500)
    x = rng.permutation(np.vstack([a, b]))
    h, f = learn_classes(x, ["f_hz", "zeta"], n_components=2, names=["healthy", "fault"], source="test")
    assert (h.name, f.name) == ("healthy", "fault")
    assert np.allclose(h.mean, [44.0, 0.05], atol=[0.05, 0.001]) and np.allclose(f.mean, [47.0, 0.02], atol=[0.05, 0.001])
    assert np.allclose(h.cov, [[0.2, 0], [0, 4e-5]], rtol=0.15, atol=[[0.03, 1e-4], [1e-4, 6e-6]])
    assert abs(h.n - 1500) < 20 and abs(f.n - 500) < 20
    with pytest.raises(ValueError, match="too few"):
        learn_classes(x[:3], ["f_hz", "zeta"], n_components=2)
    with pytest.raises(ValueError, match="NaN"):
        learn_classes(np.array([[np.nan, 1.0]] * 10), ["f_hz", "zeta"])


def _pole(mode, f, z, re, im):
    return Pole(mode=mode, f_hz=f, zeta=z, re=re, im=im, f_sd=0.1, zeta_sd=0.01, cov_z=[[1.0, 0.5], [0.5, 2.0]],
                cov_fz=[[3.0, 0.25], [0.25, 4.0]])


def test_observation_builds_multi_mode_vectors_and_covariance():
    poles = {1: _pole(1, 44.0, 0.05, 0.9, 0.3), 2: _pole(2, 120.0, 0.02, 0.5, 0.7)}
    x, c = observation(["f_hz", "zeta@2", "zeta", "im@2"], poles, mode=1)
    assert x.tolist() == [44.0, 0.02, 0.05, 0.7]
    assert c.tolist() == [[3.0, 0, 0.25, 0], [0, 4.0, 0, 0], [0.25, 0, 4.0, 0], [0, 0, 0, 2.0]]
    assert observation(["f_hz@3"], poles, mode=1) is None


def test_reference_class_format_is_validated_and_round_trips(tmp_path):
    with pytest.raises(ValueError, match="symmetric"):
        ReferenceClass(name="a", features=["f_hz", "zeta"], mean=[0, 0], cov=[[1, 0.1], [0, 1]], n=1)
    with pytest.raises(ValueError, match="2x2"):
        ReferenceClass(name="a", features=["f_hz", "zeta"], mean=[0, 0], cov=[[1]], n=1)
    with pytest.raises(ValueError, match="field"):
        parse_feature("speed")
    with pytest.raises(ValueError, match="integer"):
        parse_feature("zeta@x")
    dump_classes([HEALTHY], tmp_path / "classes.json")
    assert load_classes(tmp_path / "classes.json") == [HEALTHY]
