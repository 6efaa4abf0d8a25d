"""The seed's own measured poles (../shared/data/measured/seed_poles.csv) against the FE rig."""
import os
from pathlib import Path

import pytest

from service.diagnosis.poles_mode import diagnose_poles, fe_direction_freqs

ROOT = Path(__file__).resolve().parents[2]
SHARED = Path(os.environ.get("POLEWATCH_SHARED", ROOT.parent / "shared"))
CSV = SHARED / "data" / "measured" / "seed_poles.csv"
pytestmark = pytest.mark.skipif(not CSV.is_file(), reason="shared seed data not present")


def test_nominal_isotropic_model_cannot_split():
    fh, fv = fe_direction_freqs("seed-a")
    assert abs(fh - fv) < 0.01


def test_reference_split_names_support_anisotropy():
    r = diagnose_poles(CSV, "seed-a")
    assert r["residuals_nominal"]["split_measured_hz"] == pytest.approx(1.3)
    assert abs(r["residuals_nominal"]["split_nominal_hz"]) < 0.01
    # the best isotropic calibration splits the difference: 0.65 Hz off in each direction
    assert r["calibration"]["error_rms_hz"] == pytest.approx(0.65, abs=0.01)
    assert r["cause"] == "support_anisotropy"
    c = {c["cause"]: c for c in r["candidates"]}["support_anisotropy"]
    assert c["parameters"]["stiffness_ratio_kxx_kyy"] > 1.0   # horizontal stiffer
    assert c["predicted_hz"]["horizontal"] == pytest.approx(44.0, abs=0.1)
    assert c["predicted_hz"]["vertical"] == pytest.approx(42.7, abs=0.1)
    assert r["gain"] > 0.8
    assert "split" in r["explanation"]


def test_looseness_against_reference():
    r = diagnose_poles(CSV, "seed-a", condition="looseness", reference="reference")
    assert r["cause"] == "looseness"
    c = {c["cause"]: c for c in r["candidates"]}
    assert c["looseness"]["parameters"]["loose_stiffness_factor"] < 1.0
    assert c["looseness"]["gain"] > c["support_anisotropy"]["gain"]
    assert r["gain"] > 0.5


def test_no_split_is_no_fault(tmp_path):
    p = tmp_path / "p.csv"
    p.write_text("condition,direction,f_hz\nreference,horizontal,43.3\nreference,vertical,43.35\n")
    r = diagnose_poles(p, "seed-a")
    assert r["cause"] == "none"


def test_bad_file_is_a_clear_error(tmp_path):
    p = tmp_path / "p.csv"
    p.write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="columns"):
        diagnose_poles(p, "seed-a")


def test_seed_table_verdicts_over_the_uncertainty_sweep():
    """Issue #14: the verdict holds for f_sd 0.1-0.25 Hz, or the report says the data cannot decide.
    The reference split (0.65 Hz rms off the isotropic model) is 6.5 sd at 0.1 Hz but 2.6 sd at 0.25 Hz,
    below the 3-sd bar: undecided. Looseness against the reference (5.42 Hz) holds at every value."""
    ref = diagnose_poles(CSV, "seed-a")
    sweep = {row["f_sd_hz"]: row["cause"] for row in ref["info"]["sd_sweep"]}
    assert sweep[0.1] == "support_anisotropy" and sweep[0.25] == "none"
    assert ref["info"]["decided"] is False
    assert "cannot decide" in ref["explanation"]
    loose = diagnose_poles(CSV, "seed-a", condition="looseness", reference="reference")
    assert {row["cause"] for row in loose["info"]["sd_sweep"]} == {"looseness"}
    assert loose["info"]["decided"] is True and "holds" in loose["explanation"]


def test_sweep_includes_the_given_uncertainty():
    r = diagnose_poles(CSV, "seed-a", f_sd=0.3, sweep=(0.1,))
    assert [row["f_sd_hz"] for row in r["info"]["sd_sweep"]] == [0.1, 0.3]
    assert r["cause"] == "none" and r["info"]["decided"] is False
