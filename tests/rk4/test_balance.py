"""Balancing: GLS recovers a known unbalance; on the measured campaign, with whole conditions held
out, the extended model beats the nominal one and the study's physics figures; sealed files."""
import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from service.balance.data import GMM, MIL, PROBES, Condition, read_conditions
from service.balance.evaluate import STUDY, cross_validate, metrics
from service.balance.methods import estimate, fit_influence


def _synthetic_conditions(rng, n, H, S_sd):
    out = []
    for i in range(n):
        U = (rng.uniform(0, 40, 2) * np.exp(1j * rng.uniform(-np.pi, np.pi, 2))) * GMM
        speeds = {}
        for sid, rpm in (("N1", 1005.0), ("N2", 1206.0)):
            common = S_sd * (rng.standard_normal() + 1j * rng.standard_normal())  # shared by the probes
            e = common * np.ones(4) + 0.1 * S_sd * (rng.standard_normal(4) + 1j * rng.standard_normal(4))
            speeds[sid] = {"rpm": rpm, "r": H[sid] @ U + e, "n": 3, "rows": None}
        out.append(Condition(f"S{i:03d}", speeds, U))
    return out


def test_empirical_gls_recovers_known_unbalance_within_its_sd():
    rng = np.random.default_rng(5)
    H = {s: (rng.standard_normal((4, 2)) + 1j * rng.standard_normal((4, 2))) * 5e-3 for s in ("N1", "N2")}
    conds = _synthetic_conditions(rng, 120, H, 2e-8)
    inf = fit_influence("empirical", conds[:90])
    est = estimate(inf, conds[90:])
    z = []
    for e, c in zip(est, conds[90:]):
        for k in range(2):
            sd = e["sd"][f"disk{k + 1}_gmm"] * GMM
            z += [((e["U"][k] - c.U[k]) / sd).real, ((e["U"][k] - c.U[k]) / sd).imag]
    z = np.array(z)
    assert np.mean(np.abs(z) < 1.96) > 0.85
    assert np.max(np.abs(z)) < 5


def test_metrics_known_answer():
    est = np.array([[10 + 0j, 0], [0, 30j]])
    true = np.array([[12 + 0j, 0], [0, 30j * np.exp(1j * np.radians(10))]])
    m = metrics(est, true)
    assert m["rmse_gmm"] == pytest.approx(np.sqrt(4 / 4)) and m["mae_gmm"] == pytest.approx(0.5)
    assert m["phase_deg"] == pytest.approx(10.0) and m["phase_points"] == 1
    assert m["auc"] == pytest.approx(1.0)


@pytest.fixture(scope="module")
def campaign(rk4_data):
    return read_conditions(rk4_data / "features_dev.csv")


def test_extended_beats_nominal_and_study_on_heldout_conditions(campaign, measured_bode):
    r = cross_validate(campaign, ("nominal", "extended"), bode=measured_bode, folds=10, seed=0)
    a, b = r["methods"]["nominal"]["metrics"], r["methods"]["extended"]["metrics"]
    assert b["n_conditions"] == len(campaign) == 69
    assert b["rmse_gmm"] < a["rmse_gmm"] and b["phase_deg"] < a["phase_deg"]
    assert b["rmse_gmm"] < STUDY["physics"]["rmse_gmm"] and b["phase_deg"] < STUDY["physics"]["phase_deg"]


def _sealed_copy(src, dst):
    with open(src, newline="") as fh:
        rows = list(csv.DictReader(fh))
        cols = list(rows[0])
    label_cols = [c for c in cols if c.startswith(("U1_", "U2_"))] + ["disk1_loaded", "disk2_loaded"]
    for r in rows:
        for c in label_cols:
            r[c] = ""
        r["labeled"], r["config"], r["block"] = "0", "sealed", "blind"
    with open(dst, "w", newline="") as fh:
        w = csv.DictWriter(fh, cols)
        w.writeheader()
        w.writerows(rows)


def test_cli_sealed_file_every_condition(rk4_data, measured_bode, tmp_path):
    sealed = tmp_path / "sealed.csv"
    _sealed_copy(rk4_data / "features_dev.csv", sealed)
    assert not any(c.labelled for c in read_conditions(sealed))
    bode_json = tmp_path / "bode.json"
    bode_json.write_text(json.dumps(measured_bode))
    out = tmp_path / "u.json"
    p = subprocess.run([sys.executable, "-m", "polewatch.cli", "balance", "--rig", "rk4", "--train",
                        str(rk4_data / "features_dev.csv"), "--bode", str(bode_json), "--vectors", str(sealed),
                        "--json", str(out)], capture_output=True, text=True, check=False, timeout=300)
    assert p.returncode == 0, p.stderr
    d = json.loads(out.read_text())
    assert set(d) == {"method", "conditions"} and d["method"] == "extended"
    assert len(d["conditions"]) == 69
    keys = {"condition_id", "disk1_gmm", "disk1_angle_deg", "disk2_gmm", "disk2_angle_deg", "sd"}
    assert all(set(c) == keys and set(c["sd"]) == keys - {"condition_id", "sd"} for c in d["conditions"])
    # labels never reach a prediction: the sealed file's estimates equal the labelled file's
    inf = fit_influence("extended", read_conditions(rk4_data / "features_dev.csv"), bode=measured_bode)
    ref = {e["condition_id"]: e for e in estimate(inf, read_conditions(rk4_data / "features_dev.csv"))}
    for c in d["conditions"]:
        assert c["disk1_gmm"] == pytest.approx(ref[c["condition_id"]]["disk1_gmm"], rel=1e-9, abs=1e-9)


def test_bad_features_file(tmp_path):
    f = tmp_path / "x.csv"
    f.write_text("condition_id,speed_id,rpm\nA,N1,1000\n")
    with pytest.raises(ValueError, match="missing column"):
        read_conditions(f)


def test_units_stated():
    assert MIL == pytest.approx(25.4e-6) and GMM == 1e-6 and PROBES[0] == "plane1_x"
