"""The reduced model's second mode (#14) against the FE rotor it is reduced from.

Known answer: the FE model's steady unbalance response at the probe
(``service.physics.modal.unbalance_response``), which the reduced model does not share code with.
Above the first critical the FE 1X rises towards the second bending pair (180 Hz); the one-mode
model's mass line cannot follow it.
"""
from __future__ import annotations

import numpy as np
import pytest

from service.diagnosis.model import nominal_reduced
from service.diagnosis.reduced import second_mode_1x, simulate
from service.physics.faults import SupportAnisotropy
from service.physics.modal import campbell, unbalance_response

RPM = np.linspace(500.0, 7000.0, 27)


def _complex_1x(m, rpm):
    """The reduced model's steady 1X, (X, Y) complex [m]: first mode analytic plus the second mode's."""
    W = rpm * 2 * np.pi / 60
    # second_mode_1x gives Re(A e^{j phi}): at phi = 0 that is Re A, at phi = -pi/2 it is Im A
    x0, y0 = second_mode_1x(m, np.zeros_like(W), W)
    x1, y1 = second_mode_1x(m, np.full_like(W, -np.pi / 2), W)
    out = []
    for K, turn, a2 in ((m.w0**2 * (1 + m.aniso), 1.0, x0 + 1j * x1), (m.w0**2 * (1 - m.aniso), -1j, y0 + 1j * y1)):
        out.append(turn * m.ecc * W**2 / (K - W**2 + 2j * m.zeta * np.sqrt(K) * W) + a2)
    return out


def _aniso_of_first_pair(faults) -> float:
    c = campbell("seed-a", [0.0], n_modes=2, faults=faults)
    fy, fx = c.freq_hz[0, 0], c.freq_hz[0, 1]  # kx > ky: the x pair is the higher one
    return float((fx**2 - fy**2) / (fx**2 + fy**2))


def test_nominal_second_mode_comes_from_the_fe_rig():
    one, two = nominal_reduced("seed-a", second_mode=False), nominal_reduced("seed-a")
    assert not one.has_second_mode and two.has_second_mode
    c = campbell("seed-a", [0.0], n_modes=4)
    assert two.f2 == pytest.approx(float(np.mean(c.freq_hz[0, 2:4])))
    assert two.f0 == one.f0 and two.ecc == one.ecc  # the first mode is untouched
    assert 1.2 < two.split2 < 3.0  # the second pair leans more on the supports than the first


def test_second_mode_brings_the_healthy_bode_above_the_critical_to_the_fe():
    _, X, _ = unbalance_response("seed-a", RPM)
    hi = RPM >= 4000
    err = {}
    for two in (False, True):
        Mx, _ = _complex_1x(nominal_reduced("seed-a", two), RPM)
        err[two] = float(np.max(np.abs(Mx[hi] - X[hi]) / np.abs(X[hi])))
    assert err[False] > 0.5, err  # the mass line misses the FE's rise by more than half
    assert err[True] < 0.2, err


def test_second_mode_carries_a_support_anisotropy_to_the_high_speed_1x():
    faults = (SupportAnisotropy(ratio=2.0),)
    _, X, Y = unbalance_response("seed-a", RPM, faults=faults)
    a = _aniso_of_first_pair(faults)
    ratio_fe = abs(Y[-1]) / abs(X[-1])  # the softer y support moves more at 7000 rpm
    assert ratio_fe > 1.5
    ratios, errs = {}, {}
    for two in (False, True):
        Mx, My = _complex_1x(nominal_reduced("seed-a", two).with_(aniso=a), RPM)
        ratios[two] = abs(My[-1]) / abs(Mx[-1])
        hi = RPM >= 4000
        errs[two] = float(np.median(np.abs(My[hi] - Y[hi]) / np.abs(Y[hi]) + np.abs(Mx[hi] - X[hi]) / np.abs(X[hi])))
    assert ratios[False] < 1.1  # one mode: above the critical both directions ride the same mass line
    assert 1.15 < ratios[True] <= ratio_fe, ratios
    assert errs[True] < 0.6 * errs[False], errs


def test_simulate_adds_the_second_mode_to_the_integrated_first():
    """At a constant 6000 rpm the simulated probe signals' 1X equals the analytic two-mode response:
    the integrated first mode plus ``second_mode_1x`` (whose sign convention the FE tests above check)."""
    m = nominal_reduced("seed-a", second_mode=True).with_(aniso=0.03, force_noise=0.0, sensor_noise=0.0)
    fs, rpm = 2048.0, 6000.0
    t = np.arange(int(10 * fs)) / fs
    W = rpm * 2 * np.pi / 60
    phi = W * t
    x, y = simulate(m, phi, np.full_like(t, W), fs, seed=0, substeps=8)
    last = t > 6.0  # the first mode's start-up transient has decayed (time constant 0.64 s)
    A = np.column_stack([np.cos(phi[last]), -np.sin(phi[last])])  # Re(H e^{j phi}) = Hr cos - Hi sin
    Hx, Hy = (complex(*np.linalg.lstsq(A, s[last], rcond=None)[0]) for s in (x, y))
    Ex, Ey = (v[0] for v in _complex_1x(m, np.array([rpm])))
    assert abs(Hx - Ex) / abs(Ex) < 0.02 and abs(Hy - Ey) / abs(Ey) < 0.02, (Hx, Ex, Hy, Ey)
    # and the same run without the second mode misses it by its share
    x1, _ = simulate(m.with_(mode2=0j), phi, np.full_like(t, W), fs, seed=0, substeps=8)
    H1 = complex(*np.linalg.lstsq(A, x1[last], rcond=None)[0])
    assert abs(H1 - Ex) / abs(Ex) > 0.3


@pytest.mark.parametrize("aniso,preload_p", [(0.6, 0.0), (-0.6, 0.0), (-0.4, 0.3)])
def test_a_large_split_candidate_keeps_the_second_mode_finite(aniso, preload_p):
    """Candidates reach |a| ~0.5 on a strongly split record; 1 - r a would turn negative there."""
    m = nominal_reduced("seed-a", second_mode=True).with_(aniso=aniso, preload_p=preload_p)
    W = np.linspace(10.0, 750.0, 200)
    x2, y2 = second_mode_1x(m, W * 0.1, W)
    assert np.all(np.isfinite(x2)) and np.all(np.isfinite(y2)) and np.abs(x2).max() > 0
