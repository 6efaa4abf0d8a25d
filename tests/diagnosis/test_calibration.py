"""Calibration that reaches real machines (bounded) and says when it fails; mode finding at any fs."""
import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from service.diagnosis.calibrate import Bounds
from service.diagnosis.diagnose import diagnose_record, prepare_record
from service.diagnosis.features import extract
from service.diagnosis.hidden import draw_case, measure
from service.diagnosis.model import nominal_reduced
from service.diagnosis.modes import stable_mode

sys.path.insert(0, str(Path(__file__).resolve().parent))
from jeffcott import run_up

NOM = nominal_reduced("seed-a")  # f0 37.4 Hz, zeta 0.0066
DAMP, FREQ = 7.6, 1.15  # the seed rig's measured zeta ~0.05 and first mode ~43 Hz against the model's


def test_calibration_reaches_the_seed_rig_damping_and_frequency():
    case = draw_case(401, "none", duration=60.0)
    case = dataclasses.replace(case, model=case.model.with_(zeta=NOM.zeta * DAMP, f0=NOM.f0 * FREQ))
    rec = measure(case)
    d = diagnose_record(rec["t"], rec["x"], rec["y"], rec["key"], keep_features=False)
    cal = d.calibration
    b = Bounds()
    assert b.zeta[0] <= cal["damping_scale"] <= b.zeta[1] and b.f0[0] <= cal["f0_hz"] / NOM.f0 <= b.f0[1]
    assert cal["at_bound"] == []
    # within the old range (x0.48-2.0) the damping could not get there; now within a factor 1.4
    assert DAMP / 1.4 < cal["damping_scale"] < DAMP * 1.4, cal["damping_scale"]
    assert abs(cal["f0_hz"] / (NOM.f0 * FREQ) - 1) < 0.02, cal["f0_hz"]
    assert not cal["worse_than_nominal"] and cal["heldout_error"] < 0.3 * cal["nominal_heldout_error"]
    assert d.cause == "none", d.explanation
    assert f"damping x{cal['damping_scale']:.2f}" in d.explanation
    assert "the calibrated nominal model explains the record" in d.explanation


def test_calibration_on_an_independent_rotor_stays_in_bounds():
    """The independent Verlet-integrated Jeffcott rotor at 1024 Hz with coloured probe noise: the
    calibrated zeta and f0 land near its true 0.05 / 43 Hz (no x0.000 stiffness, no bound hit)."""
    rec = run_up(1024.0, 60.0, f0=NOM.f0 * FREQ, zeta=NOM.zeta * DAMP, e=abs(NOM.ecc) * DAMP,
                 force_noise=0.03, sensor_noise=0.05e-6, seed=3)
    d = diagnose_record(rec["t"], rec["x"], rec["y"], rec["key"], keep_features=False)
    cal = d.calibration
    assert cal["at_bound"] == []
    assert DAMP / 1.5 < cal["damping_scale"] < DAMP * 1.5, cal["damping_scale"]
    assert abs(cal["f0_hz"] / (NOM.f0 * FREQ) - 1) < 0.03, cal["f0_hz"]
    assert d.info["input"]["decimation"] == 2


def test_a_failed_calibration_is_flagged_and_no_verdict_rests_on_it():
    rec = measure(draw_case(101, "none", duration=60.0))
    # forced bad: the first mode may only move to x0.70-0.701 of the nominal one (the record has x1.0)
    d = diagnose_record(rec["t"], rec["x"], rec["y"], rec["key"], keep_features=False, bounds=Bounds(f0=(0.7, 0.701)))
    cal = d.calibration
    assert cal["heldout_error"] > cal["nominal_heldout_error"]
    assert cal["worse_than_nominal"] is True
    assert d.cause == "unexplained"
    assert "worse on held-out data than the nominal one" in d.explanation
    assert any(s.startswith("first-mode frequency") for s in cal["at_bound"])


@pytest.mark.parametrize("split,seed", [(0.0, 11), (0.03, 12),
                                        pytest.param(0.0, 12, marks=pytest.mark.slow),
                                        pytest.param(0.03, 11, marks=pytest.mark.slow)])
def test_first_mode_is_the_same_at_512_2560_and_10240_hz(split, seed):
    """One machine (first mode 43 Hz, zeta 0.05, probe noise with a 391 Hz ringing where fs allows)
    logged at three rates: the stabilised first mode per direction agrees within 3 combined standard
    errors between the rates and lies within 1 Hz of the true one. (The single AR(4) band median at
    the native 512 Hz read 46-48 Hz here: 1X leakage from the keyphasor timing takes a pole pair.)"""
    got = {}
    for fs in (512.0, 2560.0, 10240.0):
        r = run_up(fs, 60.0, f0=43.0, split=split, zeta=0.05, e=abs(NOM.ecc) * DAMP, force_noise=0.03,
                   sensor_noise=0.05e-6, seed=seed)
        t, x, y, phi, om, fsd, bands, info = prepare_record(r["t"], r["x"], r["y"], r["key"], 2.0)
        assert fsd == pytest.approx(512.0)
        m = extract(t, x, y, phi, om, bands, keep_residual=True)
        s = stable_mode(m.resid, fsd, m.f_rot)
        assert np.all(s["bands"] >= 10)
        got[fs] = (s["f_hz"], s["se_hz"])
    fd = 43.0 * np.sqrt(1 - 0.05**2)  # damped natural frequency
    truth = np.array([fd * (1 + split), fd * (1 - split)])
    for fs, (med, _) in got.items():
        assert np.all(np.abs(med - truth) < 1.0), (fs, med)
    for a in got:
        for b in got:
            if a < b:
                (ma, sa), (mb, sb) = got[a], got[b]
                assert np.all(np.abs(ma - mb) < 3 * np.hypot(sa, sb)), (a, b, ma, mb, sa, sb)
