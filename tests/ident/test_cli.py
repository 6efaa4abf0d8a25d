"""`polewatch identify`: the contract used by checks outside the test suite."""
import csv
import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from polewatch.cli import app
from schemas.poles import Pole

from .simdata import rotor_record

POLE_KEYS = {"mode", "f_hz", "zeta", "re", "im", "f_sd", "zeta_sd", "harmonic", "cov_z", "cov_fz"}
WINDOW_KEYS = {"t0", "t1", "speed_rpm", "channel", "quality", "poles"}


@pytest.fixture(scope="module")
def record():
    rng = np.random.default_rng(0)
    r = rotor_record(rng, 512 * 6, rpm=1500.0, unbalance=3.0)
    r2 = rotor_record(rng, 512 * 6, rpm=1500.0, unbalance=3.0)
    return {"t": r["t"], "x": r["x"], "y": r2["x"], "key": r["key"]}


def _write(tmp_path, record, fmt, drop=()):
    cols = {k: v for k, v in record.items() if k not in drop}
    if fmt == "csv":
        p = tmp_path / "rec.csv"
        with p.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(list(cols))
            for row in zip(*cols.values()):
                w.writerow([repr(float(v)) for v in row])
    elif fmt == "npz":
        p = tmp_path / "rec.npz"
        np.savez(p, **cols)
    else:
        p = tmp_path / "rec.parquet"
        pq.write_table(pa.table(cols), p)
    return p


def _run(args):
    res = CliRunner().invoke(app, ["identify", *args])
    return res


@pytest.mark.parametrize("fmt", ["csv", "npz", "parquet"])
def test_contract(tmp_path, record, fmt):
    p = _write(tmp_path, record, fmt)
    out = tmp_path / "out.json"
    res = _run(["--input", str(p), "--x", "x", "--y", "y", "--key", "key", "--units", "m",
                "--window", "512", "--hop", "512", "--order", "2", "--harmonics", "1",
                "--forgetting", "1", "--sigma", "3", "--json", str(out)])
    assert res.exit_code == 0, res.output
    doc = json.loads(out.read_text())
    assert doc["fs"] == pytest.approx(512.0)
    assert len(doc["windows"]) == 12     # 6 windows x 2 channels
    for w in doc["windows"]:
        assert WINDOW_KEYS <= set(w)
        assert w["channel"] in ("x", "y") and w["quality"] == [] and w["ok"]
        assert w["speed_rpm"] == pytest.approx(1500.0, rel=2e-3)
        assert w["t1"] > w["t0"]
        assert len(w["poles"]) == 1
        p0 = w["poles"][0]
        assert set(p0) == POLE_KEYS
        Pole.model_validate(p0)
        assert np.array(p0["cov_z"]).shape == (2, 2) and np.array(p0["cov_fz"]).shape == (2, 2)
        # one window of 512: f_sd ~0.5 Hz; the ARX estimate is within 5 sd of the truth
        assert abs(p0["f_hz"] - 44.0) < 5 * p0["f_sd"]
    # mode ids are stable across windows of a channel
    assert len({w["poles"][0]["mode"] for w in doc["windows"] if w["channel"] == "x"}) == 1


def test_no_key_column_warns_and_runs_plain_ar(tmp_path, record):
    p = _write(tmp_path, record, "npz", drop=("key",))
    out = tmp_path / "out.json"
    res = _run(["--input", str(p), "--harmonics", "2", "--json", str(out)])
    assert res.exit_code == 0
    assert "warning" in res.output and "key" in res.output
    doc = json.loads(out.read_text())
    assert doc["config"]["harmonics"] == 0 and doc["warnings"]
    assert all(w["speed_rpm"] is None for w in doc["windows"])


def test_auto_order_and_forgetting_with_overlap(tmp_path, record):
    p = _write(tmp_path, record, "npz")
    out = tmp_path / "out.json"
    res = _run(["--input", str(p), "--order", "auto", "--window", "512", "--hop", "256",
                "--forgetting", "0.995", "--harmonics", "1", "--json", str(out), "--whirl"])
    assert res.exit_code == 0, res.output
    doc = json.loads(out.read_text())
    chans = {w["channel"] for w in doc["windows"]}
    assert chans == {"x", "y", "xy"}
    assert len(doc["windows"]) == 3 * 11
    assert all(w["order"] >= 1 for w in doc["windows"])


def test_non_uniform_time_is_a_clear_error(tmp_path, record):
    rec = dict(record)
    rec["t"] = record["t"].copy()
    rec["t"][100:] += 0.003
    p = _write(tmp_path, rec, "npz")
    res = _run(["--input", str(p), "--json", str(tmp_path / "o.json")])
    assert res.exit_code == 2
    assert "not uniform" in res.output
    assert not (tmp_path / "o.json").exists()


def test_bad_order_and_missing_columns(tmp_path, record):
    p = _write(tmp_path, record, "npz")
    res = _run(["--input", str(p), "--order", "two"])
    assert res.exit_code == 2 and "--order" in res.output
    res = _run(["--input", str(p), "--x", "a", "--y", "b"])
    assert res.exit_code == 2 and "columns" in res.output


def test_nan_samples_flag_window(tmp_path, record):
    rec = {k: v.copy() for k, v in record.items()}
    rec["x"][700] = np.nan
    p = _write(tmp_path, rec, "csv")
    res = _run(["--input", str(p), "--harmonics", "1"])
    assert res.exit_code == 0
    doc = json.loads(res.stdout)
    bad = [w for w in doc["windows"] if not w["ok"]]
    assert len(bad) == 1 and bad[0]["channel"] == "x" and bad[0]["t0"] == pytest.approx(1.0)
    assert "nan" in bad[0]["quality"] and bad[0]["poles"] == []


def test_missing_pulse_flagged(tmp_path, record):
    from service.ident.angle import rising_edges

    rec = {k: v.copy() for k, v in record.items()}
    e = rising_edges(rec["key"])
    i = int(np.ceil(e[40]))   # turn 40 is at ~1.6 s: window 1 (512..1023)
    rec["key"][i - 1:i + 3] = rec["key"].min()
    p = _write(tmp_path, rec, "npz")
    res = _run(["--input", str(p), "--harmonics", "1"])
    assert res.exit_code == 0
    doc = json.loads(res.stdout)
    flagged = {w["t0"] for w in doc["windows"] if "missing_pulse" in w["quality"]}
    assert flagged == {1.0}
