"""Rule evaluation: geometry against peers, levels with hysteresis, delays, and each rule kind
firing and clearing through ``step``."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hs
from matplotlib.path import Path as MplPath
from scipy.spatial.distance import mahalanobis

from schemas.alarms import Ellipse, Polygon, RuleSpec
from schemas.classes import ReferenceClass
from schemas.poles import Pole
from schemas.wire import TransientState
from service.alarms.rules import Condition, Observation, classify, debounce, ellipse_radius, inside_polygon, step


def pole(mode=1, f=44.0, zeta=0.05, re=0.9, im=0.3, cov_fz=((0.04, 0.0), (0.0, 1e-4)), harmonic=0) -> Pole:
    return Pole(mode=mode, f_hz=f, zeta=zeta, re=re, im=im, f_sd=math.sqrt(cov_fz[0][0]),
                zeta_sd=math.sqrt(cov_fz[1][1]), cov_z=[[1e-6, 0], [0, 1e-6]], cov_fz=[list(r) for r in cov_fz],
                harmonic=harmonic)


def obs(t=0.0, *poles: Pole, speed=3000.0, state=TransientState.steady, ok=True, point="p1", channel="x") -> Observation:
    return Observation(t_s=t, point=point, channel=channel, speed_rpm=speed, state=state, ok=ok,
                       poles={p.mode: p for p in poles})


def run(spec: RuleSpec, observations, classes=None) -> list[int]:
    """Debounced level after each observation."""
    cond, mem, out = Condition(), {}, []
    for o in observations:
        r = step(spec, o, cond, mem, classes or {})
        cond, mem = r.condition, r.memory
        out.append(cond.level)
    return out


# ---------------------------------------------------------------------------------------------- geometry


@settings(max_examples=200, deadline=None)
@given(hs.floats(-5, 5), hs.floats(-5, 5), hs.floats(0.1, 3), hs.floats(0.1, 3), hs.floats(-math.pi, math.pi))
def test_ellipse_radius_is_the_quadratic_form(x, y, a, b, angle):
    e = Ellipse(center=(0.5, -0.25), axes=(a, b), angle_rad=angle)
    r = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    A = r @ np.diag([1 / a**2, 1 / b**2]) @ r.T
    d = np.array([x - 0.5, y + 0.25])
    assert ellipse_radius(x, y, e) == pytest.approx(math.sqrt(d @ A @ d), rel=1e-9, abs=1e-12)


def test_ellipse_boundary_points_have_radius_one():
    e = Ellipse(center=(44.0, 0.05), axes=(2.0, 0.01), angle_rad=0.3)
    for th in np.linspace(0, 2 * np.pi, 13):
        u, v = 2.0 * math.cos(th), 0.01 * math.sin(th)
        x = 44.0 + u * math.cos(0.3) - v * math.sin(0.3)
        y = 0.05 + u * math.sin(0.3) + v * math.cos(0.3)
        assert ellipse_radius(x, y, e) == pytest.approx(1.0)


def test_point_in_polygon_agrees_with_matplotlib():
    rng = np.random.default_rng(4)
    star = [(math.cos(t) * (1 + 0.6 * (k % 2)), math.sin(t) * (1 + 0.6 * (k % 2)))
            for k, t in enumerate(np.linspace(0, 2 * np.pi, 10, endpoint=False))]
    path = MplPath(star)
    pts = rng.uniform(-2, 2, size=(2000, 2))
    ours = np.array([inside_polygon(x, y, star) for x, y in pts])
    assert np.array_equal(ours, path.contains_points(pts))
    assert 0.2 < ours.mean() < 0.8


# ---------------------------------------------------------------------------------------------- levels


def test_classify_high_with_hysteresis_and_danger():
    spec = RuleSpec(kind="rate", alert=1.0, danger=2.0, hysteresis=0.2)
    assert classify(spec, 1.1, 0) == 1
    assert classify(spec, 0.9, 1) == 1  # inside the deadband: holds
    assert classify(spec, 0.79, 1) == 0
    assert classify(spec, 2.1, 1) == 2
    assert classify(spec, 1.9, 2) == 2 and classify(spec, 1.7, 2) == 1
    assert classify(spec, 1.0, 0) == 0  # strictly above the setpoint


def test_classify_low_rule_mirrors_and_transient_multiplier():
    spec = RuleSpec(kind="damping_floor", alert=0.02, danger=0.01, hysteresis=0.005, transient_multiplier=2.0)
    assert classify(spec, 0.019, 0) == 1 and classify(spec, 0.024, 1) == 1 and classify(spec, 0.026, 1) == 0
    assert classify(spec, 0.009, 0) == 2
    # in a transient a low setpoint is divided by the multiplier: 0.02 -> 0.01
    assert classify(spec, 0.015, 0, in_transient=True) == 0
    assert classify(spec, 0.009, 0, in_transient=True) == 1
    assert classify(spec, float("nan"), 1) == 1  # NaN holds


def test_on_delay_needs_the_condition_to_persist():
    c = Condition()
    levels = []
    for t, raw in [(0, 1), (1, 1), (2, 1), (3, 1)]:
        c = debounce(c, raw, t, on_delay_s=2.0, off_delay_s=0)
        levels.append(c.level)
    assert levels == [0, 0, 1, 1]
    # an interruption restarts the wait
    c, levels = Condition(), []
    for t, raw in [(0, 1), (1, 0), (2, 1), (3, 1), (4, 1)]:
        c = debounce(c, raw, t, on_delay_s=2.0, off_delay_s=0)
        levels.append(c.level)
    assert levels == [0, 0, 0, 0, 1]


def test_off_delay_holds_the_alarm():
    c = Condition(level=1)
    levels = []
    for t, raw in [(0, 0), (4, 0), (5, 0)]:
        c = debounce(c, raw, t, on_delay_s=0, off_delay_s=5.0)
        levels.append(c.level)
    assert levels == [1, 1, 0]


# ---------------------------------------------------------------------------------------------- rule kinds


def test_damping_floor_fires_escalates_and_clears():
    spec = RuleSpec(kind="damping_floor", mode=1, alert=0.02, danger=0.01)
    zetas = [0.05, 0.019, 0.009, 0.015, 0.03]
    assert run(spec, [obs(i, pole(zeta=z)) for i, z in enumerate(zetas)]) == [0, 1, 2, 1, 0]


def test_damping_floor_without_mode_takes_the_worst_pole():
    spec = RuleSpec(kind="damping_floor", alert=0.02)
    assert run(spec, [obs(0, pole(1, zeta=0.05), pole(2, f=120, zeta=0.01))]) == [1]


def test_region_leave_healthy_ellipse_in_f_zeta():
    healthy = Ellipse(center=(44.0, 0.05), axes=(1.0, 0.02))
    spec = RuleSpec(kind="region", mode=1, region=healthy, sense="leave", danger=2.0)
    pts = [(44.0, 0.05), (44.9, 0.05), (45.5, 0.05), (46.5, 0.05), (44.2, 0.06)]
    assert run(spec, [obs(i, pole(f=f, zeta=z)) for i, (f, z) in enumerate(pts)]) == [0, 0, 1, 2, 0]


def test_region_enter_fault_polygon_in_z_plane():
    fault = Polygon(vertices=[(0.8, 0.4), (1.0, 0.4), (1.0, 0.6), (0.8, 0.6)])
    spec = RuleSpec(kind="region", mode=1, plane="z", region=fault, sense="enter")
    pts = [(0.9, 0.3), (0.9, 0.5), (0.95, 0.55), (0.7, 0.5)]
    assert run(spec, [obs(i, pole(re=x, im=y)) for i, (x, y) in enumerate(pts)]) == [0, 1, 1, 0]


def test_region_rule_only_in_its_speed_band():
    healthy = Ellipse(center=(44.0, 0.05), axes=(1.0, 0.02))
    spec = RuleSpec(kind="region", mode=1, region=healthy, rpm_min=2000, rpm_max=4000)
    far = pole(f=50.0)
    assert run(spec, [obs(0, far, speed=1000), obs(1, far, speed=3000), obs(2, far, speed=5000)]) == [0, 1, 0]


def test_distance_rule_matches_scipy_and_names_the_nearest_class():
    healthy = ReferenceClass(name="healthy", features=["f_hz", "zeta"], mean=[44.0, 0.05],
                             cov=[[0.25, 0.001], [0.001, 1e-4]], n=100, source="test")
    rub = ReferenceClass(name="rub", features=["f_hz", "zeta"], mean=[47.0, 0.03], cov=[[0.25, 0], [0, 1e-4]], n=50,
                         source="test")
    whirl = ReferenceClass(name="whirl", features=["f_hz", "zeta"], mean=[42.0, 0.01], cov=[[0.25, 0], [0, 1e-4]], n=50,
                           source="test")
    spec = RuleSpec(kind="distance", mode=1, class_name="healthy", candidates=["healthy", "rub", "whirl"], alert=3.0)
    classes = {c.name: c for c in (healthy, rub, whirl)}
    p = pole(f=46.8, zeta=0.032)
    r = step(spec, obs(0, p), Condition(), {}, classes)
    vi = np.linalg.inv(np.array(healthy.cov) + np.array(p.cov_fz))
    assert r.measurement.value == pytest.approx(mahalanobis([46.8, 0.032], healthy.mean, vi))
    assert r.measurement.class_name == "rub" and r.condition.level == 1
    back = step(spec, obs(1, pole(f=44.1, zeta=0.049)), r.condition, r.memory, classes)
    assert back.condition.level == 0 and back.measurement.class_name == "healthy"


def test_distance_rule_approaching_a_fault_class():
    rub = ReferenceClass(name="rub", features=["f_hz", "zeta"], mean=[47.0, 0.03], cov=[[0.25, 0], [0, 1e-4]], n=50,
                         source="test")
    spec = RuleSpec(kind="distance", mode=1, class_name="rub", approach=True, alert=2.0)
    assert run(spec, [obs(0, pole(f=44.0, zeta=0.05)), obs(1, pole(f=47.1, zeta=0.031)),
                      obs(2, pole(f=44.0, zeta=0.05))], {"rub": rub}) == [0, 1, 0]


def test_rate_rule_on_frequency():
    spec = RuleSpec(kind="rate", mode=1, quantity="f_hz", alert=0.5, danger=2.0)
    fs = [44.0, 44.1, 44.8, 47.0, 47.1]  # per 1 s: -, 0.1, 0.7, 2.2, 0.1 Hz/s
    assert run(spec, [obs(i, pole(f=f)) for i, f in enumerate(fs)]) == [0, 0, 1, 2, 0]


def test_rate_rule_on_damping_uses_real_time_steps():
    spec = RuleSpec(kind="rate", mode=1, quantity="zeta", alert=0.001)
    # 0.004 change over 10 s = 4e-4 /s: no alarm; 0.004 over 2 s = 2e-3 /s: alarm
    assert run(spec, [obs(0, pole(zeta=0.05)), obs(10, pole(zeta=0.046)), obs(12, pole(zeta=0.042))]) == [0, 0, 1]


def test_not_ok_window_is_inhibited_and_holds():
    spec = RuleSpec(kind="damping_floor", mode=1, alert=0.02)
    assert run(spec, [obs(0, pole(zeta=0.01), ok=False), obs(1, pole(zeta=0.01)), obs(2, pole(zeta=0.05), ok=False),
                      obs(3, pole(zeta=0.05))]) == [0, 1, 1, 0]
    no_inhibit = spec.model_copy(update={"inhibit_not_ok": False})
    assert run(no_inhibit, [obs(0, pole(zeta=0.01), ok=False)]) == [1]


def test_missing_mode_holds_the_condition():
    spec = RuleSpec(kind="damping_floor", mode=1, alert=0.02)
    assert run(spec, [obs(0, pole(zeta=0.01)), obs(1, pole(mode=2, zeta=0.05))]) == [1, 1]


# ---------------------------------------------------------------------------------------------- pole selection


def test_region_nearest_in_band_ignores_a_spurious_pole_that_took_the_mode_id():
    # the demo's fan-1 after a tracker restart (#16): id 0 went to a restarted estimator's f 28 Hz,
    # zeta 0.37 pole, the real first mode (37.4 Hz) came back as id 1; a second mode at 170 Hz
    healthy = Ellipse(center=(37.4, 0.012), axes=(2.0, 0.03))
    by_id = RuleSpec(kind="region", mode=0, region=healthy)
    nearest = RuleSpec(kind="region", region=healthy, f_band=(18.7, 56.1), pick="nearest")
    o = obs(0, pole(0, f=28.06, zeta=0.373), pole(1, f=37.43, zeta=0.008), pole(2, f=170.0, zeta=0.08))
    assert step(by_id, o, Condition(), {}, {}).measurement.value == pytest.approx(math.hypot(9.34 / 2, 0.361 / 0.03))
    m = step(nearest, o, Condition(), {}, {}).measurement
    assert (m.mode, m.value) == (1, pytest.approx(math.hypot(0.03 / 2, 0.004 / 0.03)))
    # the worst pick over the same band takes the spurious pole: nearest is what 'leave' means here
    worst = nearest.model_copy(update={"pick": "worst"})
    assert step(worst, o, Condition(), {}, {}).measurement.mode == 0


def test_region_nearest_alarms_when_no_pole_of_the_band_is_inside():
    # mill-3: the preload moves the y mode to 44.3 Hz; the 170 Hz pole is outside the band
    healthy = Ellipse(center=(37.4, 0.012), axes=(2.0, 0.03))
    spec = RuleSpec(kind="region", region=healthy, f_band=(18.7, 56.1), pick="nearest")
    r = step(spec, obs(0, pole(3, f=44.3, zeta=0.009), pole(4, f=170.0, zeta=0.08)), Condition(), {}, {})
    assert r.measurement.mode == 3 and r.measurement.value == pytest.approx(math.hypot(6.9 / 2, 0.003 / 0.03))
    assert r.condition.level == 1
    # no pole in the band: nothing measured, the condition holds
    held = step(spec, obs(1, pole(4, f=170.0, zeta=0.08)), r.condition, r.memory, {})
    assert held.measurement is None and held.condition.level == 1


def test_harmonic_poles_are_left_out_when_asked():
    # a forced 1X response looks like an undamped pole: not a stability problem of the mode
    spec = RuleSpec(kind="damping_floor", alert=0.002, f_band=(18.7, 56.1), include_harmonics=False)
    o = obs(0, pole(0, f=37.5, zeta=0.009), pole(1, f=40.0, zeta=0.0001, harmonic=1))
    assert step(spec, o, Condition(), {}, {}).measurement.value == pytest.approx(0.009)
    with_h = spec.model_copy(update={"include_harmonics": True})
    assert step(with_h, o, Condition(), {}, {}).measurement.value == pytest.approx(0.0001)
    # and on a rule by mode id: the flagged pole is not measured at all
    by_id = RuleSpec(kind="damping_floor", mode=1, alert=0.002, include_harmonics=False)
    assert step(by_id, o, Condition(), {}, {}).measurement is None


def test_damping_floor_in_band_takes_the_lowest_damping_of_the_band():
    spec = RuleSpec(kind="damping_floor", alert=0.002, f_band=(18.7, 56.1))
    o = obs(0, pole(0, f=30.0, zeta=0.4), pole(1, f=37.4, zeta=0.001), pole(2, f=170.0, zeta=0.0005))
    r = step(spec, o, Condition(), {}, {})
    assert (r.measurement.mode, r.measurement.value, r.condition.level) == (1, 0.001, 1)


def test_band_edges_are_inclusive():
    spec = RuleSpec(kind="damping_floor", alert=0.002, f_band=(20.0, 50.0))
    assert step(spec, obs(0, pole(0, f=20.0, zeta=0.001)), Condition(), {}, {}).measurement is not None
    assert step(spec, obs(0, pole(0, f=50.0, zeta=0.001)), Condition(), {}, {}).measurement is not None
    assert step(spec, obs(0, pole(0, f=50.01, zeta=0.001)), Condition(), {}, {}).measurement is None


def test_damping_floor_on_the_upper_confidence_bound():
    # zeta 0.001 +- 0.004 (one window's estimate): not surely below a 0.002 floor; 0.001 +- 0.0002 is
    spec = RuleSpec(kind="damping_floor", mode=1, alert=0.002, zeta_sigma=3.0)
    unsure = pole(zeta=0.001, cov_fz=((0.04, 0.0), (0.0, 0.004 ** 2)))
    sure = pole(zeta=0.001, cov_fz=((0.04, 0.0), (0.0, 0.0002 ** 2)))
    r = step(spec, obs(0, unsure), Condition(), {}, {})
    assert r.measurement.value == pytest.approx(0.013) and r.condition.level == 0
    r = step(spec, obs(1, sure), Condition(), {}, {})
    assert r.measurement.value == pytest.approx(0.0016) and r.condition.level == 1
    assert step(spec.model_copy(update={"zeta_sigma": 0.0}), obs(0, unsure), Condition(), {}, {}).condition.level == 1
    with pytest.raises(ValueError, match="zeta_sigma"):
        RuleSpec(kind="region", region=Ellipse(center=(37.4, 0.012), axes=(2.0, 0.03)), zeta_sigma=3.0)


def test_pole_selection_specs_are_validated():
    e = Ellipse(center=(37.4, 0.012), axes=(2.0, 0.03))
    with pytest.raises(ValueError, match="f_band"):
        RuleSpec(kind="region", region=e, f_band=(50.0, 20.0))
    with pytest.raises(ValueError, match="f_band"):
        RuleSpec(kind="region", region=e, f_band=(-1.0, 20.0))
    with pytest.raises(ValueError, match="mode is None"):
        RuleSpec(kind="region", region=e, mode=0, f_band=(20.0, 50.0))
    with pytest.raises(ValueError, match="mode is None"):
        RuleSpec(kind="region", region=e, mode=0, pick="nearest")
    with pytest.raises(ValueError, match="region rule"):
        RuleSpec(kind="damping_floor", alert=0.002, pick="nearest")
    # stored rules without the new fields read back as before
    old = RuleSpec.model_validate({"kind": "region", "mode": 0, "region": e.model_dump()})
    assert (old.f_band, old.include_harmonics, old.pick, old.zeta_sigma) == (None, True, "worst", 0.0)


def test_rule_specs_are_validated():
    with pytest.raises(ValueError, match="region"):
        RuleSpec(kind="region")
    with pytest.raises(ValueError, match="class_name"):
        RuleSpec(kind="distance", alert=3)
    with pytest.raises(ValueError, match="danger"):
        RuleSpec(kind="damping_floor", alert=0.02, danger=0.03)
    with pytest.raises(ValueError, match="rpm_min"):
        RuleSpec(kind="damping_floor", alert=0.02, rpm_min=5000, rpm_max=1000)
    with pytest.raises(ValueError, match="semi-axes"):
        Ellipse(center=(0, 0), axes=(0, 1))


def test_event_message_says_what_a_confidence_floor_measured():
    from schemas.poles import PoleFrame
    from service.alarms.engine import event_message

    frame = PoleFrame(site="s", machine="fan-1", point="brg", channel="y", seq=1, t0_ns=0, t1_ns=1, speed_rpm=3000.0,
                      order=4)
    spec = RuleSpec(kind="damping_floor", alert=0.002, zeta_sigma=3.0)
    assert event_message(spec, frame, 0.0016, 2, 1, None) == "fan-1/brg/y mode 2: zeta + 3 sd = 0.0016 (alert)"
    plain = spec.model_copy(update={"zeta_sigma": 0.0})
    assert event_message(plain, frame, 0.0016, 2, 1, None) == "fan-1/brg/y mode 2: zeta = 0.0016 (alert)"
