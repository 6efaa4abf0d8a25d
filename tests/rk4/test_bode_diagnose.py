"""Bode diagnosis: a hidden extension in a synthetic Bode is named with a held-out gain; the
measured run-up's report has the nominal and the extended errors and the record-mode shape."""
import json
import subprocess
import sys

import numpy as np
import pytest

from service.diagnosis.bode.diagnose import diagnose_bode
from service.diagnosis.bode.model_bode import ModelParams, influence, model_for, poles

RECORD_KEYS = {"residuals_nominal", "calibration", "candidates", "cause", "gain", "explanation", "info"}


def synthetic_bode(p: ModelParams, seed: int):
    """700 x-probe 1X points of the rk4 model ``p`` from 1040 to 3500 rpm: unbalance on both disks,
    runout, 0.15 um complex noise."""
    rng = np.random.default_rng(seed)
    rpm = np.sort(rng.uniform(1040, 3500, 700))
    h = influence(model_for("rk4", p), rpm, [7], [9, 21])[:, 0, :]
    H = h @ np.array([12e-6 * np.exp(0.5j), 5e-6 * np.exp(2.0j)]) + (1.2e-6 - 0.4e-6j)
    return rpm, H + 0.15e-6 * (rng.standard_normal(rpm.size) + 1j * rng.standard_normal(rpm.size))


@pytest.fixture(scope="module")
def hidden_preload():
    """The rk4 model, stiffer and damped, with a mid-span directional spring splitting the first
    mode (1629 / 1732 rpm), seen by the x probe; unbalance on both disks, runout, noise."""
    p = ModelParams(1.25, 0.02).with_ext("preload", k=4.5e3, angle=0.7, node=15)
    return (*synthetic_bode(p, 3), p)


def test_hidden_split_is_named_with_heldout_gain(hidden_preload):
    rpm, H, true = hidden_preload
    d = diagnose_bode(rpm, H, "rk4")
    assert d["cause"] == "preload", d["explanation"]
    assert d["gain"] >= 0.10
    c = next(x for x in d["candidates"] if x["cause"] == d["cause"])
    assert c["heldout_error_after"] < c["heldout_error_before"]
    ext = sorted(q["rpm"] for q in d["model_poles"]["extended"][:2])
    want = sorted(q["rpm"] for q in poles(model_for("rk4", true), ext[0], 2))
    assert np.allclose(ext, want, rtol=5e-3), (ext, want)
    got = c["parameters"]["parameters"]
    assert abs(got["k"] / 4.5e3 - 1) < 0.05 and abs(got["angle"] - 0.7) < 0.05, got


def test_no_extension_on_a_plain_model():
    rng = np.random.default_rng(4)
    rpm = np.sort(rng.uniform(1040, 3500, 700))
    h = influence(model_for("rk4", ModelParams(1.25, 0.02)), rpm, [7], [9, 21])[:, 0, :]
    H = h @ np.array([12e-6, 3e-6j]) + 0.15e-6 * (rng.standard_normal(rpm.size) + 1j * rng.standard_normal(rpm.size))
    d = diagnose_bode(rpm, H, "rk4")
    assert d["cause"] == "none", d["explanation"]
    assert abs(d["calibration"]["stiffness_scale"] / 1.25 - 1) < 0.02


def test_measured_reports_errors_and_any_named_cause_gains(measured_bode):
    d = measured_bode
    assert RECORD_KEYS <= set(d)
    cal = d["calibration"]
    # the calibrated model beats the nominal one on the held-out speed bands
    assert cal["heldout_error"] < cal["nominal_heldout_error"]
    assert cal["gain_vs_nominal"] > 0
    for c in d["candidates"]:
        if c["applicable"]:
            assert c["heldout_error_before"] > 0 and c["heldout_error_after"] > 0
    if d["cause"] not in ("none", "unexplained"):
        assert d["gain"] > 0
    assert d["cause"] in ("none", "unexplained", "support_anisotropy", "preload")


def test_cli_bode_json_and_report(rk4_data, tmp_path):
    out, rep = tmp_path / "d.json", tmp_path / "r.html"
    p = subprocess.run([sys.executable, "-m", "polewatch.cli", "diagnose", "--bode", str(rk4_data / "runup_1x.csv"),
                        "--rig", "rk4", "--json", str(out), "--report", str(rep)],
                       capture_output=True, text=True, check=False, timeout=300)
    assert p.returncode == 0, p.stderr
    d = json.loads(out.read_text())
    assert RECORD_KEYS <= set(d) and d["mode"] == "bode"
    assert "<img" in rep.read_text() and (tmp_path / "r_bode.png").stat().st_size > 10_000


def test_cli_bode_bad_file(tmp_path):
    f = tmp_path / "bad.csv"
    f.write_text("rpm,amp\n1000,1\n")
    p = subprocess.run([sys.executable, "-m", "polewatch.cli", "diagnose", "--bode", str(f), "--rig", "rk4",
                        "--json", str(tmp_path / "o.json")], capture_output=True, text=True, check=False, timeout=120)
    assert p.returncode == 2 and "amplitude column" in p.stderr


def test_fast_sweep_is_named_transient_passage():
    """A run-up at 600 rpm/s through a lightly damped critical: the steady-state model cannot follow
    the ringing after the critical, the swept one can."""
    from service.diagnosis.bode.model_bode import swept_influence
    from service.diagnosis.bode.sweep import sweep_grid

    rng = np.random.default_rng(8)
    rev, rpm = 0, [1040.0]
    while rpm[-1] < 3500:  # one row per revolution, 600 rpm/s
        rpm.append(rpm[-1] + 600.0 * 60.0 / rpm[-1])
        rev += 1
    rpm = np.array(rpm)
    lm = model_for("rk4", ModelParams(1.25, 0.01))
    B = swept_influence(lm, sweep_grid(rpm), 7, [9, 21], 1640.0)
    H = B @ np.array([12e-6, 2e-6, 3e-6, -1e-6]) + (0.5e-6 + 0.2e-6j)
    H = H + 0.1e-6 * (rng.standard_normal(rpm.size) + 1j * rng.standard_normal(rpm.size))
    d = diagnose_bode(rpm, H, "rk4")
    c = next(x for x in d["candidates"] if x["cause"] == "transient_passage")
    assert c["applicable"] and c["gain"] >= 0.10, d["explanation"]
    assert d["cause"] == "transient_passage"
    assert abs(c["parameters"]["stiffness_scale"] / 1.25 - 1) < 0.03


def test_support_tensor_is_the_rotated_principal_stiffnesses():
    from service.diagnosis.bode.model_bode import support_tensor

    kxx, kyy, kxy = support_tensor(2.0, 4.0, 0.0)
    assert (kxx, kyy, kxy) == pytest.approx((4.0, 1.0, 0.0))
    kxx, kyy, kxy = support_tensor(2.0, 4.0, np.pi / 4)  # k1 4, k2 1 at 45 deg
    assert (kxx, kyy, kxy) == pytest.approx((2.5, 2.5, 1.5))
    # invariants: trace and determinant of the tensor do not depend on the angle
    for a in np.linspace(0, np.pi, 7):
        xx, yy, xy = support_tensor(2.0, 4.0, a)
        assert xx + yy == pytest.approx(5.0) and xx * yy - xy**2 == pytest.approx(4.0)


def test_anisotropic_supports_at_an_angle_to_the_probe_are_named_with_their_angle():
    """Supports stiffer along 0.5 rad from the probe's x (ratio 3 at a tenth of the nominal
    bushing stiffness: the first mode split into two): named support_anisotropy, poles and angle
    recovered."""
    true = ModelParams(1.25, 0.02).with_ext("support_anisotropy", ratio=3.0, k_scale=0.1, angle=0.5)
    rpm, H = synthetic_bode(true, 5)
    d = diagnose_bode(rpm, H, "rk4")
    assert d["cause"] == "support_anisotropy", d["explanation"]
    c = next(x for x in d["candidates"] if x["cause"] == d["cause"])
    assert c["gain"] >= 0.10
    got = c["parameters"]["parameters"]
    # the axis is defined modulo pi, and (ratio, angle) ~ (1 / ratio, angle + pi / 2)
    ang = got["angle"] if got["ratio"] >= 1 else got["angle"] + np.pi / 2
    assert abs(np.angle(np.exp(2j * (ang - 0.5)))) / 2 < 0.05, got
    assert max(got["ratio"], 1 / got["ratio"]) == pytest.approx(3.0, rel=0.1), got
    ext = sorted(q["rpm"] for q in d["model_poles"]["extended"][:2])
    want = sorted(q["rpm"] for q in poles(model_for("rk4", true), ext[0], 2))
    assert np.allclose(ext, want, rtol=5e-3), (ext, want)
