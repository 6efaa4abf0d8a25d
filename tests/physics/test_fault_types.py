"""Typed faults: validated SI fields, the text form round-trips, each stamps its documented terms."""
import math

import numpy as np
import pytest

from service.physics import (
    FAULTS,
    Looseness,
    Misalignment,
    OilWhirl,
    Preload,
    Rub,
    SupportAnisotropy,
    Unbalance,
    build_model,
    fault_text,
    load_rig,
    parse_fault,
)
from service.physics.beam import X, Y, dof

ALL = [Unbalance(mass=3e-3, phase=0.3), SupportAnisotropy(ratio=1.2, node=3), Looseness(gap=5e-5, axes=2),
       Preload(force=7.0, direction="x"),
       Rub(annular=True, clearance=5e-6), OilWhirl(model="long"), Misalignment(static=5.0, direction="-y")]


@pytest.mark.parametrize("f", ALL, ids=lambda f: f.name)
def test_text_form_round_trips(f):
    assert FAULTS[f.name] is type(f)
    assert parse_fault(fault_text(f)) == f
    assert parse_fault(f.name) == type(f)()  # the name alone: every default


@pytest.mark.parametrize("cls, kw, match", [
    (Unbalance, {"mass": -1e-3}, "mass"), (Unbalance, {"node": 2.5}, "integer"), (SupportAnisotropy, {"ratio": 0.0}, "positive"),
    (Looseness, {"k_ratio": 1.5}, "k_ratio"), (Looseness, {"gap": -1e-6}, "gap"), (Looseness, {"axes": 4}, "axes"),
    (Preload, {"direction": "up"}, "direction"), (Preload, {"force": float("nan")}, "force"), (Rub, {"annular": 2}, "annular"),
    (Rub, {"mu": -0.1}, "mu"), (OilWhirl, {"model": "tilting"}, "model"), (Misalignment, {"force": "abc"}, "not a number"),
])
def test_bad_fields_are_clear_errors(cls, kw, match):
    with pytest.raises(ValueError, match=match):
        cls(**kw)


@pytest.mark.parametrize("fault, match", [(Unbalance(node=40), "outside"), (Looseness(node=6), "no linear support"),
                                          (SupportAnisotropy(node=6), "no linear support")])
def test_faults_checked_against_the_rig(fault, match):
    with pytest.raises(ValueError, match=match):
        build_model("seed-a", [fault])


def _node_block(A, node):
    idx = [dof(node, X), dof(node, Y)]
    return A[np.ix_(idx, idx)] if A.ndim == 2 else A[idx]


def test_preload_and_misalignment_stamp_their_terms():
    base = build_model("seed-a")
    a = 0.4
    m = build_model("seed-a", [Preload(force=7.0, direction=a, node=10, k=3e3),
                               Misalignment(force=2.0, phase=0.2, node=1, static=5.0, direction="x")])
    e = np.array([math.cos(a), math.sin(a)])
    np.testing.assert_allclose(_node_block(m.K - base.K, 10), 3e3 * np.outer(e, e), atol=1e-9)
    np.testing.assert_allclose(_node_block(m.F0 - base.F0, 10), 7.0 * e)
    np.testing.assert_allclose(_node_block(m.F0 - base.F0, 1), [5.0, 0.0])
    np.testing.assert_allclose(_node_block(m.W2c, 1), [2 * math.cos(0.2), 2 * math.sin(0.2)])
    np.testing.assert_allclose(_node_block(m.W2s, 1), [-2 * math.sin(0.2), 2 * math.cos(0.2)])


def test_anisotropy_keeps_the_geometric_mean_and_looseness_moves_the_support_into_an_element():
    rig = load_rig("seed-a")
    s = next(s for s in rig.supports if s.node == 3)
    base, m = build_model(rig), build_model(rig, [SupportAnisotropy(ratio=1.44, node=3)])
    d = _node_block(m.K - base.K, 3)
    np.testing.assert_allclose([d[0, 0], d[1, 1]], [s.kxx * 0.2, s.kyy * (1 / 1.2 - 1)], rtol=1e-9)
    # support faults stamp before assembly whatever their place in the list
    f = [Looseness(node=3, k_ratio=0.2), SupportAnisotropy(ratio=1.44, node=3)]
    m1, m2 = build_model(rig, f), build_model(rig, f[::-1])
    assert np.array_equal(m1.K, m2.K) and len(m1.nonlinear) == len(m2.nonlinear) == 1
    el = m1.nonlinear[0]
    assert el.label == "looseness" and el.node == 3
    np.testing.assert_allclose(el.params[:4], [s.kxx * 1.2, s.kyy / 1.2, 0.2, 20e-6])
    np.testing.assert_allclose(_node_block(m1.K - base.K, 3), -np.diag([s.kxx, s.kyy]), rtol=1e-9)
