"""`polewatch diagnose`: the JSON contract on a record file and on a poles file."""
import json
import os
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from polewatch.cli import app
from service.diagnosis.hidden import draw_case, measure

ROOT = Path(__file__).resolve().parents[2]
SHARED = Path(os.environ.get("POLEWATCH_SHARED", ROOT.parent / "shared"))
CSV = SHARED / "data" / "measured" / "seed_poles.csv"
KEYS = {"residuals_nominal", "calibration", "candidates", "cause", "gain", "explanation"}
CAND_KEYS = {"cause", "parameters", "heldout_error_before", "heldout_error_after", "gain", "score"}


def test_record_mode_contract(tmp_path):
    rec = measure(draw_case(7, "support_anisotropy", duration=50.0))
    f = tmp_path / "run.npz"
    np.savez(f, **rec)
    out, rep = tmp_path / "out.json", tmp_path / "rep.md"
    r = CliRunner().invoke(app, ["diagnose", "--measured", str(f), "--rig", "seed-a", "--json", str(out), "--report", str(rep)])
    assert r.exit_code == 0, r.output
    d = json.loads(out.read_text())
    assert KEYS <= set(d)
    assert d["candidates"] and all(CAND_KEYS <= set(c) for c in d["candidates"])
    for c in d["candidates"]:
        assert c["gain"] == pytest.approx(1 - c["heldout_error_after"] / c["heldout_error_before"])
    assert d["cause"] in {"none", "support_anisotropy", "looseness", "preload", "rub", "oil_whirl", "misalignment"}
    text = rep.read_text()
    assert "Bode" in text and (tmp_path / "rep_poles.png").is_file() and (tmp_path / "rep_bode.png").is_file()


@pytest.mark.skipif(not CSV.is_file(), reason="shared seed data not present")
def test_poles_mode_contract(tmp_path):
    out, rep = tmp_path / "out.json", tmp_path / "rep.html"
    r = CliRunner().invoke(app, ["diagnose", "--measured-poles", str(CSV), "--rig", "seed-a", "--json", str(out), "--report", str(rep)])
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
