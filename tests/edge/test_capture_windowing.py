"""Transient states from a known speed profile; windows and their quality flags."""
import numpy as np
import pytest

from edge.capture import CaptureConfig, TransientCapture
from edge.windowing import QualityConfig, Windower, assess
from schemas.wire import Quality
from schemas.wire import TransientState as S


def profile(t):
    """rest 5 s, startup 0 -> 3000 rpm in 30 s, hold 20 s, coastdown in 30 s, rest."""
    return np.interp(t, [0, 5, 35, 55, 85, 100], [0, 0, 3000, 3000, 0, 0])


def states(cfg=CaptureConfig(), dt=0.25):
    cap = TransientCapture(cfg)
    t = np.arange(0, 100, dt)
    return t, [cap.update(ti, profile(ti)) for ti in t]


def test_states_follow_the_speed_profile():
    t, dec = states()
    st = {ti: d.state for ti, d in zip(t, dec)}
    assert st[2.0] == S.stopped
    assert st[20.0] == S.startup
    assert st[45.0] == S.steady
    assert st[70.0] == S.coastdown
    assert st[95.0] == S.stopped
    # one run index per transient, none during the hold
    runs = {d.run_index for ti, d in zip(t, dec) if 10 < ti < 80}
    assert runs == {1, 2}
    # the startup run begins where the speed leaves stop_rpm (5 s + 60/100 s)
    start = next(d.run_start for d in dec if d.state == S.startup)
    assert 5.0 < start <= 5.0 + 60 / 100 + 0.25


def test_analysis_range_drops_the_first_seconds_of_a_run():
    t, dec = states(CaptureConfig(range_start_s=10.0, range_end_s=20.0))
    kept = [ti for ti, d in zip(t, dec) if d.keep and d.state == S.startup]
    start = next(d.run_start for d in dec if d.state == S.startup)
    assert min(kept) >= start + 10.0 and max(kept) <= start + 20.0
    assert min(kept) - (start + 10.0) < 0.25  # and nothing more
    assert all(d.keep for d in dec if d.state == S.steady)


def test_delta_rpm_and_delta_t_triggers():
    t, dec = states(CaptureConfig(delta_rpm=100.0, delta_t_s=2.0))
    speeds = [profile(ti) for ti, d in zip(t, dec) if d.keep and d.state == S.startup]
    assert np.all(np.diff(speeds) >= 100.0 - 1e-9)
    assert 25 <= len(speeds) <= 31  # ~3000 rpm / 100 rpm
    steady = [ti for ti, d in zip(t, dec) if d.keep and d.state == S.steady]
    assert np.all(np.diff(steady) >= 2.0 - 1e-9) and len(steady) >= 5


def test_states_filter():
    _, dec = states(CaptureConfig(states=frozenset({S.startup, S.coastdown})))
    assert all(d.keep == (d.state in (S.startup, S.coastdown)) for d in dec)


def test_windower_size_and_hop_across_chunks():
    data = np.arange(10_000, dtype=float)
    for size, hop in [(512, 512), (512, 128), (256, 1000)]:
        w = Windower(size, hop)
        out = []
        for i in range(0, len(data), 333):
            out += w.feed(v=data[i : i + 333], u=-data[i : i + 333])
        starts = [o.start for o in out]
        assert starts == list(range(0, len(data) - size + 1, hop))
        for o in out:
            np.testing.assert_array_equal(o.data["v"], data[o.start : o.start + size])
            np.testing.assert_array_equal(o.data["u"], -data[o.start : o.start + size])


def sine(n=512, amp=50e-6, dc=1e-3, seed=0):
    rng = np.random.default_rng(seed)
    i = np.arange(n)
    return dc + amp * np.sin(2 * np.pi * 37.3 * i / 512) + 1e-7 * rng.standard_normal(n)


def test_clean_window_has_no_flags():
    assert assess(sine(), sine(seed=1), np.zeros(512, np.uint8), QualityConfig(gap_range=(0.5e-3, 2e-3))) == []


@pytest.mark.parametrize("damage,flag", [
    (lambda v: v.__setitem__(100, np.nan), Quality.nan),
    (lambda v: v.__setitem__(slice(None), 1e-3), Quality.flatline),
    (lambda v: v.__setitem__(slice(200, 300), v[200]), Quality.flatline),
    (lambda v: np.clip(v, None, 1e-3 + 30e-6, out=v), Quality.clipping),
])
def test_damaged_signal_is_flagged(damage, flag):
    x = sine()
    damage(x)
    assert flag in assess(x, sine(seed=1))
    assert flag in assess(sine(seed=1), x)


def test_gap_clip_level_and_keyphasor_flags():
    c = QualityConfig(gap_range=(1.5e-3, 2e-3), clip_level=40e-6 + 1e-3)
    q = assess(sine(), sine(seed=1), np.array([0, 1, 2, 4] + [0] * 508, np.uint8), c)
    assert q == [Quality.clipping, Quality.no_keyphasor, Quality.missing_pulse, Quality.extra_pulse, Quality.gap_out_of_range]
