"""The two keyphasor decoders on the same pulses: the edge's streaming one (edge.keyphasor, angle
known one revolution late, speed constant per revolution) and the record one of `polewatch
identify` (service.ident.angle.keyphasor_angle, whole record, edge times smoothed over 25 turns).

Both place a pulse at the interpolated crossing of the same level and interpolate the angle
linearly between pulses, so on a train whose edges are linear between samples (a triangular pulse)
they must agree with each other and with the true angle to within what linear interpolation under
acceleration alpha leaves, alpha T^2 / 8 over a revolution of T seconds, and their speeds to within
alpha T / 2 (a per-revolution mean against a value interpolated between revolution midpoints).
Missing and extra pulses must be found by both and filled / dropped alike.
"""
from __future__ import annotations

import numpy as np
import pytest

from service.ident.angle import keyphasor_angle

from .edge_modules import edge_module

_kp = edge_module("keyphasor.py")
EXTRA_PULSE, MISSING_PULSE, process = _kp.EXTRA_PULSE, _kp.MISSING_PULSE, _kp.process

FS = 8192.0
LEVEL = 0.5


def shaft(seconds: float, rpm0: float, rpm1: float) -> tuple[np.ndarray, np.ndarray, float]:
    """True angle [rad] and speed [rad/s] per sample of a linear speed ramp, and alpha [rad/s^2]."""
    n = int(seconds * FS)
    t = np.arange(n) / FS
    w0, w1 = rpm0 * 2 * np.pi / 60, rpm1 * 2 * np.pi / 60
    alpha = (w1 - w0) / seconds
    return 0.4 + w0 * t + 0.5 * alpha * t**2, w0 + alpha * t, alpha


def triangle_key(phi: np.ndarray, half_width: float = 0.2) -> np.ndarray:
    """A pulse of height 1 rising linearly from angle 0 to ``half_width`` and falling back: its
    crossing of LEVEL is at angle LEVEL * half_width of each turn."""
    a = np.mod(phi, 2 * np.pi)
    return np.clip(1.0 - np.abs(a - half_width) / half_width, 0.0, 1.0)


def decode_both(key: np.ndarray, smooth_turns: int = 25):
    e = process(key, FS, high=LEVEL, low=0.25)
    r = keyphasor_angle(key, FS, level=LEVEL, smooth_turns=smooth_turns)
    return e.angle, e.speed_rpm, np.mod(r.angle, 2 * np.pi), r.speed_rpm, e, r


def wrapped(d: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * d))


@pytest.mark.parametrize("smooth_turns", [0, 25], ids=["raw edges", "smoothed edges"])
@pytest.mark.parametrize("rpm0,rpm1", [(3000.0, 3000.0), (1500.0, 3000.0)], ids=["steady", "ramp"])
def test_the_two_decoders_agree_on_a_clean_train(rpm0, rpm1, smooth_turns):
    """Compared between the first and the last pulse (both extrapolate outside, differently). The
    record decoder's edge smoothing (Savitzky-Golay, quadratic over 25 turns) fits one polynomial
    over the first and the last half window, which under a speed ramp leaves up to ~0.04 rad
    there (the edge times of a linear ramp are not a polynomial in the turn count): with smoothing
    the comparison starts and ends half a window inside."""
    phi, omega, alpha = shaft(8.0, rpm0, rpm1)
    key = triangle_key(phi)
    ea, es, ra, rs, e, r = decode_both(key, smooth_turns)
    assert not np.any(e.flags[np.isfinite(ea)]) and r.flags == [] and r.missing == r.extra == 0
    i = np.arange(len(key))
    margin = smooth_turns // 2 + 1
    both = np.isfinite(ea) & np.isfinite(ra) & (i > r.edges[margin]) & (i < r.edges[-1 - margin])
    assert both.mean() > 0.8
    T = 2 * np.pi / omega.min()                    # longest revolution [s]
    interp = alpha * T**2 / 8 + 1e-6               # linear interpolation under acceleration [rad]
    truth = wrapped(phi - 0.2 * LEVEL)             # 0 at the pulse's crossing of LEVEL
    assert np.abs(wrapped(ea - truth))[both].max() < interp + 1e-4
    assert np.abs(wrapped(ra - truth))[both].max() < interp + 1e-4
    assert np.abs(wrapped(ea - ra))[both].max() < 2 * interp + 1e-4
    dspeed = (alpha * T / 2 + 1e-3) * 60 / (2 * np.pi)   # [rpm]
    assert np.abs(es - rs)[both].max() < dspeed + 1e-3 * rpm1
    assert np.abs(rs - omega * 60 / (2 * np.pi))[both].max() < dspeed + 1e-3 * rpm1


def test_a_missing_pulse_is_filled_alike():
    phi, omega, _ = shaft(6.0, 2400.0, 2400.0)
    key = triangle_key(phi)
    turn = np.floor(np.mod(phi, 2 * np.pi * 1e6) / (2 * np.pi))
    key[turn == 100] = 0.0                          # one pulse lost
    ea, _, ra, _, e, r = decode_both(key)
    assert r.missing == 1 and "missing_pulse" in r.flags
    assert np.any(e.flags & MISSING_PULSE)
    both = np.isfinite(ea) & np.isfinite(ra)
    assert np.abs(wrapped(ea - ra))[both].max() < 1e-3


def test_an_extra_pulse_is_dropped_alike():
    phi, omega, _ = shaft(6.0, 2400.0, 2400.0)
    key = triangle_key(phi)
    turn = np.floor(phi / (2 * np.pi))
    i = int(np.flatnonzero(turn == 100)[0]) + int(FS * 60 / 2400 / 2)   # half a turn later
    key[i - 2:i + 3] = [0.4, 0.8, 1.0, 0.8, 0.4]    # a scratch on the shaft
    ea, _, ra, _, e, r = decode_both(key)
    assert r.extra == 1 and "extra_pulse" in r.flags
    assert np.any(e.flags & EXTRA_PULSE)
    both = np.isfinite(ea) & np.isfinite(ra)
    assert np.abs(wrapped(ea - ra))[both].max() < 1e-3
