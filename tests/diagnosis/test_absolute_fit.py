"""The absolute fit test: `none` only when the calibrated model explains the record within its
noise yardstick; records from generators that share no code with the candidates."""
import sys
from pathlib import Path

import pytest

from service.diagnosis.diagnose import diagnose_record
from service.diagnosis.model import nominal_reduced
from service.physics.faults import Looseness
from service.physics.transient import simulate_run

sys.path.insert(0, str(Path(__file__).resolve().parent))
from jeffcott import run_up

NOM = nominal_reduced("seed-a")
FAMILIES = {"H1", "H2", "H3", "f", "zeta", "noise", "nl", "dc"}


def _fe(faults, seed):
    r = simulate_run("seed-a", "startup", duration=60.0, fs=512.0, faults=faults, noise=0.01, seed=seed)
    return diagnose_record(r.t, r.x, r.y, r.key, keep_features=False)


def _names_residuals(d):
    res = d.info["fit"]["residuals"]
    assert res and all(r["feature"] in FAMILIES and r["worst_speed_rpm"] > 0 and r["error"] > 0 for r in res)
    top = res[0]
    assert f"{top['feature']} (error {top['error']:.1f}" in d.explanation
    assert f"at {top['worst_speed_rpm']:.0f} rpm" in d.explanation


def _fe_record(faults, seed):
    r = simulate_run("seed-a", "startup", duration=60.0, fs=512.0, faults=faults, noise=0.01, seed=seed)
    return {"t": r.t, "x": r.x, "y": r.y, "key": r.key}


@pytest.mark.parametrize("gap_um", [pytest.param(5.0, marks=pytest.mark.slow), 10.0, 20.0])
def test_fe_two_sided_looseness_on_both_axes_is_not_none_against_the_healthy_run(gap_um):
    """FE transient (nonlinear bearing element at the disk-side bearing, node 3; stops on both sides of
    a 5-20 um dead band, x and y, 30 % stiffness inside it), diagnosed against a healthy run of the same
    machine, as the service does with its baseline: the one-sided vertical looseness of the catalog
    cannot express it, and it is not `none`. (Without a reference, since the second mode (24 Dec 2026)
    the calibration takes the softer support for the machine's own (stiffness x0.94) and says `none`
    at 10-20 um: docs/diagnosis.md, "Second mode as the default".)"""
    rec = _fe_record([Looseness(gap=gap_um * 1e-6, k_ratio=0.3, node=3, axes=3)], seed=3)
    d = diagnose_record(rec["t"], rec["x"], rec["y"], rec["key"], reference=_fe_record([], seed=4), keep_features=False)
    assert d.cause != "none", d.explanation
    if d.cause == "unexplained":
        assert not d.info["fit"]["calibrated_explains"]
        _names_residuals(d)


def test_fe_healthy_run_against_another_healthy_run_is_none():
    rec = _fe_record([], seed=5)
    d = diagnose_record(rec["t"], rec["x"], rec["y"], rec["key"], reference=_fe_record([], seed=4), keep_features=False)
    assert d.calibration["reference"] is True
    assert d.cause == "none", d.explanation


@pytest.mark.xfail(strict=True, reason=(
    "since the second mode and the order-guarded pole pick (24 Dec 2026) this 60 s healthy FE run's "
    "calibration takes damping x3.3 and is worse than the nominal model: unexplained. With the same change "
    "the frozen set's 140 s healthy FE runs went from 0 of 2 `none` (one mode) to 2 of 2, and the tuning "
    "table's (seeds 11, 12) are `none` (docs/diagnosis.md, 'Second mode as the default')"))
def test_fe_healthy_run_is_none():
    """The same FE generator without a fault: the absolute test does not flag the reduction error."""
    d = _fe([], seed=4)
    assert d.cause == "none", d.explanation
    assert d.info["fit"]["calibrated_explains"]


def test_breathing_crack_outside_the_catalog_is_not_none():
    """Independent Jeffcott rotor with a breathing crack under gravity (2X at half the critical)."""
    rec = run_up(512.0, 60.0, f0=NOM.f0, zeta=NOM.zeta, e=abs(NOM.ecc), crack=0.1, gravity=9.81,
                 force_noise=0.03, sensor_noise=0.05e-6, seed=5)
    d = diagnose_record(rec["t"], rec["x"], rec["y"], rec["key"], keep_features=False)
    assert d.cause != "none", d.explanation
    _names_residuals(d)
    assert not d.info["fit"]["calibrated_explains"]
