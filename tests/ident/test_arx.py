"""Why ARX: 1X unbalance at 3x the response rms fakes a pole for plain AR; harmonic regressors on
the keyphasor-derived angle remove it (design.md section 2, seed Table 2)."""
import numpy as np
import pytest

from service.ident import IdentConfig, identify_window
from service.ident.angle import keyphasor_angle

from .simdata import rotor_record

FS = 512.0


def _estimate(rec, harmonics, windows=16, order=2):
    kp = keyphasor_angle(rec["key"], FS)
    assert kp.flags == []
    cfg = IdentConfig(order=order, harmonics=harmonics)
    state = None
    for w in range(windows):  # state carried, forgetting 1: the estimate over the whole record
        s = slice(w * 512, (w + 1) * 512)
        est, state = identify_window(rec["x"][None, s], FS, angle=kp.angle[s] if harmonics else None,
                                     config=cfg, state=state)
    assert est[0].ok
    return est[0]


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("forcing", ["input", "output"])
def test_arx_recovers_mode_ar_does_not(seed, forcing):
    rec = rotor_record(np.random.default_rng(seed), 512 * 16, rpm=1500.0, unbalance=3.0, forcing=forcing)
    arx = _estimate(rec, harmonics=1)
    ar = _estimate(rec, harmonics=0)
    [p] = arx.poles
    assert abs(p.f_hz - 44.0) < 0.5 and abs(p.zeta - 0.05) < 0.01, (p.f_hz, p.zeta)
    [q] = ar.poles
    # plain AR(2) is pulled towards 1X (25 Hz): far outside the same tolerance
    assert abs(q.f_hz - 44.0) > 0.5 or abs(q.zeta - 0.05) > 0.01
    assert abs(q.f_hz - 44.0) > 5 * q.f_sd   # and its ellipse is confidently wrong


def test_arx_two_harmonics_during_speed_ramp():
    rec = rotor_record(np.random.default_rng(4), 512 * 16, rpm=1200.0, rpm_end=1800.0, unbalance=3.0,
                       harmonic2=1.5, forcing="input")
    p = _estimate(rec, harmonics=2).poles
    assert len(p) == 1
    assert abs(p[0].f_hz - 44.0) < 0.5 and abs(p[0].zeta - 0.05) < 0.01
    q = _estimate(rec, harmonics=1).poles   # 2X left in: not the true mode any more
    assert not (len(q) == 1 and abs(q[0].f_hz - 44.0) < 0.5 and abs(q[0].zeta - 0.05) < 0.01)


def test_speed_reported():
    rec = rotor_record(np.random.default_rng(0), 2048, rpm=1500.0)
    kp = keyphasor_angle(rec["key"], FS)
    est, _ = identify_window(rec["x"][None, :512], FS, angle=kp.angle[:512], config=IdentConfig(harmonics=1))
    assert est[0].speed_rpm == pytest.approx(1500.0, rel=2e-3)


def test_additive_runout_during_ramp_needs_lagged_harmonics():
    """An additive 1X (runout) through a 1200 -> 1800 rpm ramp: with harmonic_lags = 0 the ARX
    harmonic coefficients would have to drift with the speed and the damping comes out ~0.07;
    lagged cos/sin regressors make the model exact again."""
    rec = rotor_record(np.random.default_rng(1), 512 * 16, rpm=1200.0, rpm_end=1800.0, forcing="output")
    kp = keyphasor_angle(rec["key"], FS)
    out = {}
    for L in (0, 2):
        cfg = IdentConfig(harmonics=1, harmonic_lags=L)
        st = None
        for w in range(16):
            s = slice(w * 512, (w + 1) * 512)
            est, st = identify_window(rec["x"][None, s], FS, angle=kp.angle[s], config=cfg, state=st)
        out[L] = est[0].poles[0]
    assert abs(out[0].zeta - 0.05) > 0.015
    assert abs(out[2].f_hz - 44.0) < 0.5 and abs(out[2].zeta - 0.05) < 0.01


def test_lagged_harmonics_at_constant_speed_still_solve():
    rec = rotor_record(np.random.default_rng(2), 512 * 8, rpm=1500.0, forcing="output")
    kp = keyphasor_angle(rec["key"], FS)
    est, _ = identify_window(rec["x"][None], FS, angle=kp.angle, config=IdentConfig(harmonics=1, harmonic_lags=2))
    assert est[0].ok
    assert abs(est[0].poles[0].f_hz - 44.0) < 1.0 and abs(est[0].poles[0].zeta - 0.05) < 0.015
