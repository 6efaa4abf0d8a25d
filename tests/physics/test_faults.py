"""Each malfunction produces its documented signature (spectra of steady runs, Campbell shifts)."""
import dataclasses

import numpy as np
import pytest

from service.physics import Looseness, Preload, campbell, fault_text, load_rig, parse_fault, simulate_run
from service.physics.faults import LOOSENESS_SUBHARMONIC

U = "unbalance:mass=2e-3"  # the seed's added 2 g at 35 mm: orbits large enough to reach gaps


def orders(x, rpm, fs=512.0, orders=(0.5, 1, 2, 3)):
    x = x[-8192:] - x[-8192:].mean()
    w = np.hanning(len(x))
    X = np.abs(np.fft.rfft(x * w)) * 2 / w.sum()
    f = np.fft.rfftfreq(len(x), 1 / fs)
    return {o: X[np.abs(f - o * rpm / 60) < 0.5].max() for o in orders}


def steady(rpm, faults, seconds=20.0):
    return simulate_run("seed-a", "steady", rpm_max=rpm, duration=seconds, force_noise=0.0, faults=faults)


def first_pair(faults):
    c = campbell("seed-a", [0.0], n_modes=2, faults=faults)
    f, xs = c.freq_hz[0], c.x_share[0]
    return f[np.argmax(xs)], f[np.argmin(xs)]  # (horizontal, vertical) first mode [Hz]


def test_anisotropy_splits_horizontal_and_vertical():
    fh0, fv0 = first_pair([])
    fh, fv = first_pair(["support_anisotropy:ratio=1.2"])
    assert abs(fh0 - fv0) < 1e-6
    assert fh > fh0 > fv and fh - fv > 0.2


def test_preload_raises_frequency_in_its_direction_only():
    fh0, fv0 = first_pair([])
    fh, fv = first_pair(["preload:force=10,direction=y"])
    assert fv - fv0 > 0.5 and abs(fh - fh0) < 0.01


def test_looseness_lowers_frequency_and_adds_harmonics():
    fh0, _ = first_pair([])
    fh, _ = first_pair(["looseness"])
    assert fh < fh0 - 0.1
    base = orders(steady(2000, [U]).x, 2000)
    loose = orders(steady(2000, [U, "looseness"]).x, 2000)
    assert base[2] < 1e-6 * base[1]
    assert loose[2] > 0.02 * loose[1] and loose[3] > 0.02 * loose[1]


def line_and_floor(x, rpm, fs, order, settle=4.0, band=5.0):
    """Amplitude [m] of the ``order`` line and the median of the bins within +-band [Hz] of it (the line and
    the 1X-multiple bins left out), from an FFT over a whole, even number of revolutions after ``settle`` s."""
    f1 = rpm / 60.0
    n_rev = 2 * int((len(x) / fs - settle) * f1 / 2)
    n = int(round(n_rev / f1 * fs))
    s = x[-n:] - x[-n:].mean()
    X = np.abs(np.fft.rfft(s)) * 2 / n
    f = np.fft.rfftfreq(n, 1 / fs)
    k = int(np.argmin(np.abs(f - order * f1)))
    near = (np.abs(f - order * f1) < band) & (np.abs(np.arange(len(f)) - k) > 1)
    return X[k], np.median(X[near])


def test_looseness_subharmonic_in_its_documented_regime():
    """LOOSENESS_SUBHARMONIC: a gravity-seated loose carrier that the unbalance lifts off doubles its
    period near 2 x the loosened first mode: 1/2X far above the healthy run and the noise floor, plus 2X,
    and the loose support lowers the linearised first mode."""
    p = LOOSENESS_SUBHARMONIC
    rig = dataclasses.replace(load_rig(p["rig"]), gravity=p["gravity"])
    rpm, faults = p["rpm"], list(p["faults"])
    healthy = [f for f in faults if not isinstance(f, Looseness)]
    kw = dict(profile="steady", rpm_max=rpm, duration=8.0, fs=512.0, seed=7)  # the rig's broadband force noise
    loose = simulate_run(rig, faults=faults, **kw)
    base = simulate_run(rig, faults=healthy, **kw)
    for ch in ("x", "y"):
        half, floor = line_and_floor(getattr(loose, ch), rpm, 512.0, 0.5)
        half0, _ = line_and_floor(getattr(base, ch), rpm, 512.0, 0.5)
        assert half > 10 * half0 and half > 10 * floor, (ch, half, half0, floor)
    one, _ = line_and_floor(loose.y, rpm, 512.0, 1)
    two, _ = line_and_floor(loose.y, rpm, 512.0, 2)
    two0, _ = line_and_floor(base.y, rpm, 512.0, 2)
    half, _ = line_and_floor(loose.y, rpm, 512.0, 0.5)
    assert half > 0.3 * one  # a subharmonic of the size of 1X, not a trace
    assert two > 0.02 * one and two > 10 * two0
    loose_fault = [f for f in faults if isinstance(f, Looseness)]
    fh0, fv0 = first_pair([])
    fh, fv = first_pair(loose_fault)
    assert fv < fv0 - 1.0 and abs(fh - fh0) < 0.1  # axes = 2: only the vertical mode softens


def test_misalignment_adds_2x():
    base = orders(steady(2000, [U]).x, 2000)
    mis = orders(steady(2000, [U, "misalignment:force=5"]).x, 2000)
    assert base[2] < 1e-6 * base[1] and mis[2] > 0.02 * mis[1]


def test_rub_adds_harmonics_and_stiffens():
    rub = "rub:clearance=20e-6,k_contact=1e6,mu=0.1"
    base = orders(steady(4300, [U]).x, 4300)
    r = orders(steady(4300, [U, rub]).x, 4300)
    assert base[2] < 1e-6 * base[1] and r[2] > 0.05 * r[1] and r[3] > 0.05 * r[1]
    # stiffening: a disk pressed onto the rub screw (static 10 N towards it) has a higher vertical
    # frequency than the same disk free of contact (linearised about the static equilibrium)
    push = "preload:force=10,direction=y,node=6,k=0"
    _, fv_free = first_pair([push])
    _, fv_touch = first_pair([push, "rub:clearance=10e-6,k_contact=1e6,mu=0"])
    assert fv_touch > fv_free + 1.0


def test_fault_parsing_names_units_and_errors():
    f = parse_fault("preload:force=10,direction=y")
    assert f == Preload(force=10.0, direction=np.pi / 2, k=10.0 / 2e-3) and f.k == pytest.approx(5e3)
    assert parse_fault(fault_text(f)) == f
    with pytest.raises(ValueError, match="unknown fault"):
        parse_fault("wobble:x=1")
    with pytest.raises(ValueError, match="unknown parameter"):
        parse_fault("rub:gap=1")
    with pytest.raises(ValueError, match="not a number"):
        parse_fault("rub:clearance=abc")


@pytest.mark.parametrize("fault", ["unbalance", "support_anisotropy", "looseness", "preload", "rub",
                                   "rub:annular=1,clearance=5e-6",
                                   "oil_whirl", "oil_whirl:model=long", "oil_whirl:model=heuristic,kappa1=5e4",
                                   "misalignment:static=5"])
def test_every_fault_runs_with_its_defaults(fault):
    rec = simulate_run("seed-a", "startup", rpm_max=3000, duration=1.0, faults=[fault, U], seed=1)
    assert np.all(np.isfinite(rec.x)) and np.all(np.isfinite(rec.y)) and np.abs(rec.x).max() > 0
