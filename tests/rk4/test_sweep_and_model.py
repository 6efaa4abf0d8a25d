"""The swept-Bode simulator and the Ritz-basis model against the full FE model (peer: service.physics)."""
import numpy as np
import pytest

from service.diagnosis.bode.model_bode import ModelParams, influence, model_for, poles
from service.diagnosis.bode.sweep import oscillator_1x, sweep_grid
from service.physics import build_model, campbell, load_rig, unbalance_response


def test_constant_speed_sweep_equals_steady_state():
    g = sweep_grid(np.full(300, 1600.0))
    B = oscillator_1x(g, [2 * np.pi * 27.0], [0.03])
    W, w = 1600 * np.pi / 30, 2 * np.pi * 27.0
    ss = W**2 / (w**2 - W**2 + 2j * 0.03 * w * W)
    assert abs(B[0, 250] / ss - 1) < 0.01
    assert abs(B[1, 250] / (1j * ss) - 1) < 0.01


@pytest.mark.parametrize("p,faults,rig_changes", [
    (ModelParams(), [], {}),
    (ModelParams(1.3).with_ext("preload", k=5e3, angle=1.2, node=15), ["preload:force=0,k=5000,direction=1.2,node=15"],
     {"s": 1.3}),
    (ModelParams(1.3).with_ext("support_anisotropy", ratio=4.0, k_scale=0.1), ["support_anisotropy:ratio=4"],
     {"s": 1.3, "k": 0.1}),
])
def test_ritz_poles_match_full_fe(p, faults, rig_changes):
    import dataclasses

    r = load_rig("rk4")
    s = rig_changes.get("s", 1.0)
    k = rig_changes.get("k", 1.0)
    r = r.with_(E=r.E * s, G=r.G * s, supports=tuple(dataclasses.replace(x, kxx=x.kxx * k, kyy=x.kyy * k) for x in r.supports))
    full = campbell(build_model(r, faults), [1665.0], n_modes=2).freq_hz[0]
    ritz = [q["f_hz"] for q in poles(model_for("rk4", p), 1665.0, 2)]
    assert np.allclose(ritz, full, rtol=2e-3), (ritz, full)


def test_influence_matches_unbalance_response():
    r = load_rig("rk4")
    sp = np.array([1200.0, 1465.0, 2500.0])
    _, X, Y = unbalance_response(r, sp, node=7)
    u = sum(x.mass * x.radius * np.exp(1j * x.phase) for x in r.unbalances)
    h = influence(model_for("rk4"), sp, [7], [9])[:, :, 0] * u
    assert np.allclose(h[:, 0], X, rtol=2e-3) and np.allclose(h[:, 1], Y, rtol=2e-3)


def test_swept_influence_at_constant_speed_is_the_steady_influence():
    from service.diagnosis.bode.model_bode import swept_influence

    lm = model_for("rk4", ModelParams(1.25, 0.02))
    g = sweep_grid(np.full(400, 1500.0))
    B = swept_influence(lm, g, 7, [9, 21], 1500.0)
    h = influence(lm, [1500.0], [7], [9, 21])[0, 0]
    assert abs(B[350, 0] / h[0] - 1) < 0.01 and abs(B[350, 1] / (1j * h[0]) - 1) < 0.01
    assert abs(B[350, 2] / h[1] - 1) < 0.01
