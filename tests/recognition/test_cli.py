"""`polewatch classify train` / `predict` end to end on the shared records."""
from __future__ import annotations

import json

import numpy as np
from typer.testing import CliRunner

from polewatch.cli import app
from service.alarms.classes import load_classes

runner = CliRunner()


def test_train_on_load_0_then_predict_a_load_1_record(cwru_dir, tmp_path):
    out = tmp_path / "classes.json"
    r = runner.invoke(app, ["classify", "train", "--data", str(cwru_dir), "--out", str(out), "--load", "0",
                            "--max-windows", "8"])
    assert r.exit_code == 0, r.output
    summary = json.loads(r.output)
    assert summary["dataset"] == "cwru" and summary["method"] == "physics"
    assert set(summary["classes"]) == {"normal", "inner_race", "ball", "outer_race"}
    r = runner.invoke(app, ["classify", "predict", "--classes", str(out), "--input", str(cwru_dir / "IR007_1.npz"),
                            "--max-windows", "6", "--windows"])
    assert r.exit_code == 0, r.output
    (doc,) = [json.loads(line) for line in r.output.splitlines()]
    assert doc["record"] == "IR007_1" and doc["predicted"] == "inner_race" and len(doc["window_classes"]) == 6
    assert 0 <= doc["distance"] <= doc["limit"]
    # severity: the inner-race line stands out and its rate is the bearing's, from the catalog geometry
    assert doc["severity"]["defect"] == "bpfi" and doc["severity"]["prominence_db"] > 15
    assert doc["severity"]["line"] > 0 and 0 < doc["severity"]["zeta"] < 1


def test_pole_classes_stay_loadable_by_the_alarm_engine(cwru_dir, tmp_path):
    out = tmp_path / "classes.json"
    r = runner.invoke(app, ["classify", "train", "--data", str(cwru_dir), "--out", str(out), "--load", "0",
                            "--max-windows", "10", "--method", "poles"])
    assert r.exit_code == 0, r.output
    classes = load_classes(out)  # the alarm engine's loader accepts the file
    assert len(classes) == 4 and all("d2lim=" in c.source for c in classes)


def test_bad_bearing_is_named(cwru_dir, tmp_path):
    r = runner.invoke(app, ["classify", "train", "--data", str(cwru_dir), "--out", str(tmp_path / "c.json"),
                            "--bearing", "n=9,d=7.9mm"])
    assert r.exit_code == 2 and "lacks ['D']" in r.output
    r = runner.invoke(app, ["classify", "train", "--data", str(cwru_dir), "--out", str(tmp_path / "c.json"),
                            "--bearing", "skf-9999"])
    assert r.exit_code == 2 and "unknown bearing" in r.output


def test_wuhan_train_and_predict_unlabelled_records(wuhan_dir, tmp_path):
    out = tmp_path / "classes.json"
    r = runner.invoke(app, ["classify", "train", "--data", str(wuhan_dir), "--out", str(out)])
    assert r.exit_code == 0, r.output
    with np.load(next(wuhan_dir.glob("*.npz"))) as d:
        x, label = d["x"][[0, 40, 70, 110]], d["label"][[0, 40, 70, 110]]
    held = tmp_path / "held.npz"
    np.savez(held, x=x)  # no labels: what a check with the withheld records looks like
    r = runner.invoke(app, ["classify", "predict", "--classes", str(out), "--input", str(held)])
    assert r.exit_code == 0, r.output
    docs = [json.loads(line) for line in r.output.splitlines()]
    assert [d["label"] for d in docs] == ["unknown"] * 4
    names = {1: "normal", 2: "rub", 3: "unbalance", 4: "misalignment"}
    assert [d["predicted"] for d in docs] == [names[int(v)] for v in label]  # training data: a sanity check


def test_predict_rejects_mismatched_data(cwru_dir, wuhan_dir, tmp_path):
    out = tmp_path / "classes.json"
    assert runner.invoke(app, ["classify", "train", "--data", str(wuhan_dir), "--out", str(out)]).exit_code == 0
    r = runner.invoke(app, ["classify", "predict", "--classes", str(out), "--input", str(cwru_dir / "B007_0.npz")])
    assert r.exit_code == 2 and "trained on wuhan" in r.output
    r = runner.invoke(app, ["classify", "train", "--data", str(tmp_path), "--out", str(out)])
    assert r.exit_code == 2 and "no .npz" in r.output
