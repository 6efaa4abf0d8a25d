"""Keyphasor: known shaft angles from a synthetic pulse train, missing/extra/absent pulses flagged."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from edge.keyphasor import EXTRA_PULSE, MISSING_PULSE, NO_KEYPHASOR, Keyphasor, process

FS = 2048.0


def pulse_train(phi: np.ndarray, width: int = 1) -> np.ndarray:
    """0/1 train: 1 on the first ``width`` samples after each full turn of ``phi`` [rad]."""
    turns = np.floor(phi / (2 * np.pi))
    edge = np.flatnonzero(np.diff(turns) > 0) + 1
    key = np.zeros(len(phi))
    for k in range(width):
        key[np.minimum(edge + k, len(phi) - 1)] = 1.0
    return key


def ramp(seconds=20.0, rpm0=600.0, rpm1=3000.0):
    t = np.arange(int(seconds * FS)) / FS
    omega = 2 * np.pi / 60 * (rpm0 + (rpm1 - rpm0) * t / seconds)
    phi = np.concatenate(([0.0], np.cumsum(omega[:-1]) / FS)) + 0.3  # a turn does not start at t=0
    return t, omega, phi


def test_angle_and_speed_follow_an_accelerating_shaft():
    t, omega, phi = ramp()
    key = pulse_train(phi)
    # feed in odd-sized chunks: the result must not depend on where chunks end
    kp = Keyphasor(FS, high=0.5, low=0.2)
    parts = [kp.feed(key[i : i + 777]) for i in range(0, len(key), 777)] + [kp.flush()]
    angle = np.concatenate([p.angle for p in parts])
    speed = np.concatenate([p.speed_rpm for p in parts])
    flags = np.concatenate([p.flags for p in parts])
    assert len(angle) == len(key)
    assert not np.any(flags)
    err = np.angle(np.exp(1j * (angle - np.mod(phi, 2 * np.pi))))
    # pulse time is known to one sample (the train is sampled): error within ~1 sample of rotation
    assert np.max(np.abs(err)) < 1.5 * omega.max() / FS
    # speed averaged over 0.25 s windows equals the true mean speed (quantisation averages out)
    n = int(FS / 4)
    m = len(speed) // n * n
    est = speed[:m].reshape(-1, n).mean(axis=1)
    true = (omega[:m] * 60 / (2 * np.pi)).reshape(-1, n).mean(axis=1)
    assert np.max(np.abs(est[1:] - true[1:]) / true[1:]) < 0.01


def test_chunking_does_not_change_the_result():
    _, _, phi = ramp(5.0)
    key = pulse_train(phi, width=3)
    whole = process(key, FS, high=0.5, low=0.2)
    kp = Keyphasor(FS, high=0.5, low=0.2)
    parts = [kp.feed(key[i : i + 100]) for i in range(0, len(key), 100)] + [kp.flush()]
    np.testing.assert_allclose(np.concatenate([p.angle for p in parts]), whole.angle)


def slow_pulses(phi: np.ndarray) -> np.ndarray:
    """Pulses with 16-sample linear edges (a slow sensor), peak 1."""
    shape = np.concatenate((np.linspace(0.06, 1, 16), np.ones(16), np.linspace(1, 0.06, 16)))
    return np.convolve(pulse_train(phi), shape)[: len(phi)]


def test_hysteresis_makes_one_pulse_of_a_noisy_edge():
    _, _, phi = ramp(5.0, 1200, 1200)
    rng = np.random.default_rng(0)
    noisy = slow_pulses(phi) + 0.05 * rng.standard_normal(len(phi))
    naive = np.count_nonzero(np.diff((noisy > 0.5).astype(int)) > 0)
    kp = Keyphasor(FS, high=0.7, low=0.3)
    out = _all(kp, noisy)
    assert naive > 120  # a bare threshold sees many more edges than the 100 turns
    assert abs(kp.pulses - 100) <= 1 and kp.extra == 0
    assert not np.any(out.flags[int(FS) :])


def _all(kp, key):
    parts = [kp.feed(key), kp.flush()]
    return type(parts[0])(*(np.concatenate([getattr(p, f) for p in parts]) for f in ("angle", "speed_rpm", "flags")))


def test_missing_pulse_is_interpolated_and_flagged():
    _, _, phi = ramp(5.0, 1800, 1800)
    key = pulse_train(phi)
    edges = np.flatnonzero(key)
    key[edges[40]] = 0.0  # one turn without its pulse
    out = process(key, FS, high=0.5, low=0.2)
    flagged = np.flatnonzero(out.flags & MISSING_PULSE)
    assert edges[39] <= flagged.min() and flagged.max() < edges[41]
    err = np.angle(np.exp(1j * (out.angle - np.mod(phi, 2 * np.pi))))
    assert np.max(np.abs(err)) < 1.5 * 2 * np.pi * 30 / FS  # the interpolated turn is right too


def test_extra_pulse_is_ignored_and_flagged():
    _, _, phi = ramp(5.0, 1800, 1800)
    key = pulse_train(phi)
    edges = np.flatnonzero(key)
    extra = (edges[40] + edges[41]) // 2
    key[extra] = 1.0
    out = process(key, FS, high=0.5, low=0.2)
    assert out.flags[extra] & EXTRA_PULSE
    err = np.angle(np.exp(1j * (out.angle - np.mod(phi, 2 * np.pi))))
    assert np.max(np.abs(err)) < 1.5 * 2 * np.pi * 30 / FS


def test_no_pulses_means_no_keyphasor_with_bounded_latency():
    kp = Keyphasor(FS, high=0.5, low=0.2, min_rpm=60)
    out = kp.feed(np.zeros(int(3 * FS)))
    # at most one slowest revolution (1 s at 60 rpm) is held back waiting for a pulse
    assert kp.pending <= FS
    assert len(out) >= 2 * FS - 1
    assert np.all(out.flags & NO_KEYPHASOR) and np.all(out.speed_rpm == 0)


def test_lost_keyphasor_mid_run_is_flagged():
    _, _, phi = ramp(6.0, 1800, 1800)
    key = pulse_train(phi)
    key[int(2 * FS) : int(4 * FS)] = 0.0
    out = process(key, FS, high=0.5, low=0.2, min_rpm=300)
    bad = out.flags & NO_KEYPHASOR != 0
    assert bad[int(3 * FS)] and not bad[int(1 * FS)] and not bad[int(5.5 * FS)]


def test_negative_polarity_notch():
    _, _, phi = ramp(3.0, 1200, 1200)
    key = -8.0 - 4.0 * pulse_train(phi, width=4)  # probe at -8 V, the notch takes it to -12 V
    neg = process(key, FS, high=10.0, low=9.0, polarity=-1)
    pos = process(-key, FS, high=10.0, low=9.0)
    np.testing.assert_array_equal(neg.angle, pos.angle)
    assert np.count_nonzero(neg.flags) == 0
    assert abs(np.mean(neg.speed_rpm[int(FS):]) - 1200) < 5


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="low"):
        Keyphasor(FS, high=0.1, low=0.5)
    with pytest.raises(ValueError, match="both"):
        Keyphasor(FS, high=0.5)
    with pytest.raises(ValueError, match="sampling"):
        Keyphasor(0.0)


@settings(max_examples=25, deadline=None)
@given(rpm0=st.floats(300, 6000), rpm1=st.floats(300, 6000), phase=st.floats(0, 6.28),
       chunk=st.integers(1, 5000), width=st.integers(1, 5))
def test_any_smooth_ramp_any_chunking(rpm0, rpm1, phase, chunk, width):
    """Property: for a smooth ramp between 300 and 6000 rpm (at most 570 rpm/s), however the stream
    is chunked, every sample after the first turn gets the true angle within ~1.5 samples of
    rotation and no flag."""
    seconds = 10.0
    t = np.arange(int(seconds * FS)) / FS
    omega = 2 * np.pi / 60 * (rpm0 + (rpm1 - rpm0) * t / seconds)
    phi = np.concatenate(([0.0], np.cumsum(omega[:-1]) / FS)) + phase
    key = pulse_train(phi, width=width)
    kp = Keyphasor(FS, high=0.5, low=0.2)
    parts = [kp.feed(key[i : i + chunk]) for i in range(0, len(key), chunk)] + [kp.flush()]
    angle = np.concatenate([p.angle for p in parts])
    flags = np.concatenate([p.flags for p in parts])
    assert len(angle) == len(key)
    first_turn = int(np.ceil(60 * FS / min(rpm0, rpm1)))  # may precede the first pulse by a turn
    assert not np.any(flags[first_turn:-first_turn])
    err = np.angle(np.exp(1j * (angle - np.mod(phi, 2 * np.pi))))[first_turn:-first_turn]
    assert np.max(np.abs(err)) < 1.5 * omega.max() / FS + 1e-9
