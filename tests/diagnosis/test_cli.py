"""`polewatch diagnose`: the JSON contract on a record file and on a poles file."""
import json
import os
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from polewatch.cli import app
from service.diagnosis.diagnose import diagnose_record
from service.diagnosis.hidden import draw_case, measure
from service.diagnosis.score import split

ROOT = Path(__file__).resolve().parents[2]
SHARED = Path(os.environ.get("POLEWATCH_SHARED", ROOT.parent / "shared"))
CSV = SHARED / "data" / "measured" / "seed_poles.csv"
KEYS = {"residuals_nominal", "calibration", "candidates", "cause", "gain", "explanation"}
CAND_KEYS = {"cause", "parameters", "heldout_error_before", "heldout_error_after", "gain", "score"}


CASE = draw_case(7, "support_anisotropy", duration=50.0)  # hidden kx/ky 0.866 on a 46.5 s startup
GAIN_MIN, DELTA_MIN = 0.10, 0.08  # the significance rule as docs/diagnosis.md states it (step 7)


def test_record_mode_contract(tmp_path):
    rec = measure(CASE)
    f = tmp_path / "run.npz"
    np.savez(f, **rec)
    out, rep = tmp_path / "out.json", tmp_path / "rep.md"
    r = CliRunner().invoke(app, ["diagnose", "--measured", str(f), "--rig", "seed-a", "--json", str(out), "--report", str(rep)])
    assert r.exit_code == 0, r.output
    d = json.loads(out.read_text())
    assert KEYS <= set(d)
    assert d["candidates"] and all(CAND_KEYS <= set(c) for c in d["candidates"])
    assert d["cause"] == "support_anisotropy"
    named = max(d["candidates"], key=lambda c: c["gain"])
    assert named["cause"] == d["cause"] and d["gain"] == named["gain"]
    assert d["gain"] >= GAIN_MIN and named["heldout_error_before"] - named["heldout_error_after"] >= DELTA_MIN
    text = rep.read_text()
    assert "Absolute fit" in text and "| feature | error |" in text
    assert "Bode" in text and (tmp_path / "rep_poles.png").is_file() and (tmp_path / "rep_bode.png").is_file()


def test_record_mode_gain_and_parameter_against_the_hidden_truth():
    """Independent of the code's loss: the extended model's held-out pole frequencies [Hz] (bands
    it was not fitted on) against the calibrated model's, and the fitted kx/ky against the hidden
    one within 3 sigma, sigma from the pole estimator's own f_sd on the fit bands:
    r = (fx / fy)^2, sd_r = 2 r sqrt((sd_fx / fx)^2 + (sd_fy / fy)^2), inverse-variance mean."""
    rec = measure(CASE)
    d = diagnose_record(rec["t"], rec["x"], rec["y"], rec["key"], "seed-a")
    assert d.cause == "support_anisotropy"
    fit, held = split(d.meas.omega.size)
    m, cal, ext = d.meas.f, d.calibrated.f, d.extended.f
    ok = np.isfinite(m) & np.isfinite(cal) & np.isfinite(ext) & held[None, :]
    before, after = np.sqrt(np.mean((m - cal)[ok] ** 2)), np.sqrt(np.mean((m - ext)[ok] ** 2))
    assert before > 0.5  # the hidden split is there to explain (1.36 Hz rms)
    assert 1 - after / before >= 0.5  # measured 0.80 (the code's gain 0.80)
    both = fit & np.isfinite(d.meas.f).all(axis=0)
    fx, fy, sx, sy = d.meas.f[0, both], d.meas.f[1, both], d.meas.f_sd[0, both], d.meas.f_sd[1, both]
    r = (fx / fy) ** 2
    w = 1 / (2 * r * np.hypot(sx / fx, sy / fy)) ** 2
    sigma = 1 / np.sqrt(w.sum())
    fitted = next(c for c in d.candidates if c.cause == "support_anisotropy").parameters["stiffness_ratio_kx_ky"]
    assert abs(fitted - CASE.magnitude["ratio"]) < 3 * sigma, (fitted, CASE.magnitude["ratio"], sigma)


@pytest.mark.skipif(not CSV.is_file(), reason="shared seed data not present")
def test_poles_mode_contract(tmp_path):
    out, rep = tmp_path / "out.json", tmp_path / "rep.html"
    r = CliRunner().invoke(app, ["diagnose", "--measured-poles", str(CSV), "--rig", "seed-a", "--json", str(out),
                                 "--report", str(rep)])
    assert r.exit_code == 0, r.output
    d = json.loads(out.read_text())
    assert KEYS <= set(d) and d["cause"] == "support_anisotropy"
    assert "<img" in rep.read_text()


def test_bad_input_is_a_clear_error(tmp_path):
    f = tmp_path / "bad.csv"
    f.write_text("t,x\n0,1\n")
    r = CliRunner().invoke(app, ["diagnose", "--measured", str(f), "--json", str(tmp_path / "o.json")])
    assert r.exit_code == 2
    assert "error" in r.output


def test_record_mode_second_mode_is_the_default_and_one_mode_an_option(tmp_path):
    """A run-up of a rotor with the rig's second pair (hidden kx/ky) is diagnosed against the
    two-mode model by default (the JSON says which second mode it carried); --one-mode drops it,
    and --second-mode, which older command lines give, is the default."""
    case = draw_case(7, "support_anisotropy", duration=50.0, second_mode=True)
    f = tmp_path / "run.npz"
    np.savez(f, **measure(case))
    out = tmp_path / "out.json"
    r = CliRunner().invoke(app, ["diagnose", "--measured", str(f), "--json", str(out)])
    assert r.exit_code == 0, r.output
    d = json.loads(out.read_text())
    assert d["info"]["second_mode"]["f2_hz"] == pytest.approx(case.model.f2)
    assert d["cause"] == "support_anisotropy"
    r = CliRunner().invoke(app, ["diagnose", "--measured", str(f), "--second-mode", "--json", str(out)])
    assert r.exit_code == 0 and json.loads(out.read_text())["info"]["second_mode"]["f2_hz"] == pytest.approx(case.model.f2)
    r = CliRunner().invoke(app, ["diagnose", "--measured", str(f), "--one-mode", "--json", str(out)])
    assert r.exit_code == 0 and json.loads(out.read_text())["info"]["second_mode"] is None
