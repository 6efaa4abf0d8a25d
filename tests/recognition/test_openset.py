"""Open-set limits: calibration coverage, decisions, the token the alarm engine reads."""
from __future__ import annotations

import numpy as np
import pytest

from schemas.alarms import RuleKind, RuleSpec
from schemas.classes import ReferenceClass
from schemas.poles import Pole
from schemas.wire import TransientState
from service.alarms.rules import Observation, measure
from service.recognition import model
from service.recognition.openset import (
    UNKNOWN,
    decide,
    limit_of,
    open_set_name,
    source_with_limit,
)


def test_out_of_record_limit_covers_q_of_new_records():
    """Records of one Gaussian (each with its own offset, the between-record spread): the limit
    calibrated on 6 training records keeps about q of the windows of 200 new records inside."""
    rng = np.random.default_rng(5)

    def rec(i, label="a"):
        off = rng.normal(0, 0.5, 3)
        return model.Labelled(f"r{i}", label, off + rng.normal(0, 1, (30, 3)))

    train = [rec(i) for i in range(6)] + [model.Labelled("b", "b", rng.normal(20, 1, (30, 3)))]
    (a, b) = model.train(train, ["x", "y", "z"], q=0.9)
    assert "out-of-record" in a.calibration and "halves" in b.calibration
    inside = np.concatenate([model.distances(rec(100 + i).x, [a])[:, 0] <= a.d2_limit for i in range(200)])
    assert 0.84 < inside.mean() < 0.95  # q = 0.9, a little optimistic from 6 records
    far = model.predict_record(np.full((5, 3), 8.0), [a, b])
    assert far.predicted == UNKNOWN and far.nearest in ("a", "b") and far.d2 > far.d2_limit
    assert model.predict_record(rec(999).x, [a, b]).predicted == "a"


def test_decide_and_source_token():
    assert decide({"a": 3.0, "b": 9.0}, {"a": 5.0}) == ("a", "a", 3.0)
    assert decide({"a": 6.0, "b": 9.0}, {"a": 5.0}) == (UNKNOWN, "a", 6.0)
    assert decide({"a": 6.0}, {"a": None})[0] == "a"  # no limit: plain nearest class
    s = source_with_limit("polewatch-recognition/1 ds=x note=a", 12.5)
    assert limit_of(s) == 12.5 and limit_of(source_with_limit(s, 3.0)) == 3.0 and s.count("d2lim") == 1
    assert limit_of("gmm k=2") is None
    with pytest.raises(ValueError):
        decide({}, {})


def _pole(f, zeta):
    return Pole(mode=0, f_hz=f, zeta=zeta, re=0.0, im=0.0, f_sd=0.1, zeta_sd=0.001, cov_z=[[0, 0], [0, 0]],
                cov_fz=[[0.01, 0.0], [0.0, 1e-6]])


def test_alarm_engine_distance_rule_says_unknown_beyond_the_limit():
    """The alarm engine's distance rule names the nearest candidate, or unknown beyond its d2lim."""
    feats = ["f_hz", "zeta"]
    healthy = ReferenceClass(name="healthy", features=feats, mean=[50.0, 0.02], cov=[[1.0, 0], [0, 1e-4]], n=50,
                             source="test d2lim=9")
    rub = ReferenceClass(name="rub", features=feats, mean=[55.0, 0.02], cov=[[1.0, 0], [0, 1e-4]], n=50,
                         source="test d2lim=9")
    classes = {c.name: c for c in (healthy, rub)}
    spec = RuleSpec(kind=RuleKind.distance, mode=0, class_name="healthy", candidates=["healthy", "rub"], alert=3.0)

    def name(f):
        obs = Observation(t_s=0.0, point="p", channel="x", speed_rpm=1000.0, state=TransientState.steady, ok=True,
                          poles={0: _pole(f, 0.02)})
        return measure(spec, obs, {}, classes)[0].class_name

    assert name(55.5) == "rub" and name(50.2) == "healthy"
    assert name(70.0) == UNKNOWN  # 15 sigma from rub, beyond its limit of 3 sigma
    assert open_set_name({"healthy": 20.0, "rub": 30.0}, {"healthy": "gmm", "rub": "gmm"}) == "healthy"


def test_a_record_whose_lines_are_not_the_class_lines_is_unknown():
    """Class 'o': line A stands out (10), B does not (2). A record at A 10, B 9 is near 'o' in d^2
    with a wide class, yet B stands out where the class has none: unknown."""
    rng = np.random.default_rng(2)
    o = model.Labelled("o1", "o", np.column_stack([rng.normal(10, 3, 40), rng.normal(2, 3, 40)]))
    n = model.Labelled("n1", "n", np.column_stack([rng.normal(0, 1, 40), rng.normal(0, 1, 40)]))
    plain = model.train([o, n], ["A", "B"], q=0.99)
    lined = model.train([o, n], ["A", "B"], q=0.99, line_features=["A", "B"], line_level=6.0)
    assert {c.name: c.lines for c in lined} == {"n": [], "o": ["A"]}
    probe = np.column_stack([rng.normal(10, 0.5, 10), rng.normal(9, 0.5, 10)])
    assert model.predict_record(probe, plain).predicted == "o"
    assert model.predict_record(probe, lined).predicted == UNKNOWN
    assert set(model.predict_windows(probe, lined)) == {UNKNOWN}
    member = np.column_stack([rng.normal(10, 0.5, 10), rng.normal(2, 0.5, 10)])
    assert model.predict_record(member, lined).predicted == "o"


def test_lines_decide_carries_a_class_across_a_shift_of_the_other_features():
    """A tight class 'o' with line A standing out: a record with the same line but feature B moved
    by 8 sigma (what another defect size does) is unknown by d^2, 'o' when the lines decide; the
    class without standing-out lines ('n') keeps its d^2 limit."""
    rng = np.random.default_rng(4)
    o = model.Labelled("o1", "o", np.column_stack([rng.normal(10, 0.5, 40), rng.normal(2, 0.5, 40)]))
    o2 = model.Labelled("o2", "o", np.column_stack([rng.normal(10, 0.5, 40), rng.normal(2, 0.5, 40)]))
    n = model.Labelled("n1", "n", np.column_stack([rng.normal(0, 0.5, 40), rng.normal(0, 0.5, 40)]))
    kw: dict = {"q": 0.99, "line_features": ["A"], "line_level": 6.0}
    strict = model.train([o, o2, n], ["A", "B"], **kw)
    carried = model.train([o, o2, n], ["A", "B"], lines_decide=True, **kw)
    shifted = np.column_stack([rng.normal(10, 0.5, 10), rng.normal(2 + 8 * 1.1, 0.5, 10)])
    assert model.predict_record(shifted, strict).predicted == UNKNOWN
    assert model.predict_record(shifted, carried).predicted == "o"
    far_from_n = np.column_stack([rng.normal(0, 0.5, 10), rng.normal(-9, 0.5, 10)])
    assert model.predict_record(far_from_n, carried).predicted == UNKNOWN
