"""PUT/GET /api/v1/machines/{id}/model and its versions, on both databases: roles, rig validation
(shipped names, TOML checked by the physics loader, 422 naming the problem), versions never edited."""
from __future__ import annotations

from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from service.api.app import create_app
from service.api.settings import Settings
from service.store.writes import save_windows
from tests.api.conftest import Api, _tokens
from tests.helpers.store import window

SEED_A = (Path(__file__).resolve().parents[2] / "service" / "physics" / "rigs" / "seed-a.toml").read_text()


@pytest.fixture
def api(db_url, Session):
    with Session() as s:
        save_windows(s, [window(1, machine="m1", run_id="m1:startup:0"), window(2, machine="m2")])
        s.commit()
    tokens = _tokens(Session)
    with TestClient(create_app(Settings(db_url=db_url, presence=False))) as client:
        yield Api(client, tokens, Session, db_url)


def _put(api, body, role="engineer", machine_id=1):
    return api.call("PUT", f"/api/v1/machines/{machine_id}/model", role, json=body)


def test_bind_read_and_versions_audit(api):
    assert api.get("/api/v1/machines/1/model").status_code == 404
    r = _put(api, {"rig": "seed-a", "comment": "first", "baseline_runs": 3})
    assert r.status_code == 200, r.text
    v1 = r.json()
    assert (v1["version"], v1["active"], v1["rig"], v1["created_by"]) == (1, True, "seed-a", "test-engineer")
    assert (v1["baseline_runs"], v1["calibration_status"]) == (3, "pending")
    r = _put(api, {"rig": "seed-b", "baseline_runs": 0, "reference_run_id": 1})
    assert r.status_code == 200, r.text
    got = api.get("/api/v1/machines/1/model").json()
    assert (got["version"], got["rig"], got["calibration_status"], got["reference_run_id"]) == (2, "seed-b", "none", 1)
    vs = api.get("/api/v1/machines/1/model/versions").json()["items"]
    assert [(v["version"], v["active"], v["rig"]) for v in vs] == [(2, True, "seed-b"), (1, False, "seed-a")]
    assert vs[1]["comment"] == "first" and vs[1]["created_at"] == v1["created_at"]  # never edited
    assert api.get("/api/v1/machines/2/model").status_code == 404  # per machine


def test_viewer_and_operator_cannot_change_a_model(api):
    for role in ("viewer", "operator"):
        r = _put(api, {"rig": "seed-a"}, role=role)
        assert r.status_code == 403, r.text
    assert api.get("/api/v1/machines/1/model/versions").json()["items"] == []


def test_an_uploaded_toml_is_checked_by_the_rig_loader(api):
    r = _put(api, {"rig_toml": SEED_A.replace('name = "seed-a"', 'name = "plant-fan"'), "comment": "as built"})
    assert r.status_code == 200, r.text
    assert r.json()["rig_toml"].startswith(SEED_A[:20]) and r.json()["version"] == 1
    bad = {
        "[shaft\n": "Expected ']'",
        'name = "x"\n': "missing field 'shaft'",
        "[shaft]\nlengths = [0.1, 0.1]\ndiameters = [0.01, 0.01]\n[[supports]]\nnode = 9\n": "support node 9 outside 1..3",
        "[shaft]\nlengths = [0.1]\ndiameters = ['a']\n": "a value is wrong",
    }
    for text, why in bad.items():
        r = _put(api, {"rig_toml": text})
        assert r.status_code == 422, r.text
        assert why in r.json()["detail"], r.json()
    assert len(api.get("/api/v1/machines/1/model/versions").json()["items"]) == 1  # nothing bound by a refusal


@pytest.mark.parametrize("body,why", [
    ({"rig": "seed-z"}, "not a shipped rig"),
    ({}, "exactly one of rig"),
    ({"rig": "seed-a", "rig_toml": SEED_A}, "exactly one of rig"),
    ({"rig": "seed-a", "baseline_runs": -1}, "baseline_runs"),
    ({"rig": "seed-a", "baseline_runs": [1, 1]}, "distinct"),
    ({"rig": "seed-a", "probe_angles_deg": [45, 50]}, "within 10 deg of parallel"),
    ({"rig": "seed-a", "probe_angles_deg": [45]}, "probe_angles_deg"),
])
def test_invalid_bodies_are_422(api, body, why):
    r = _put(api, body)
    assert r.status_code == 422 and why in r.text, r.text


def test_runs_of_another_machine_and_unknown_machines(api):
    r = _put(api, {"rig": "seed-a", "reference_run_id": 1}, machine_id=2)
    assert r.status_code == 422 and "not runs of machine 2" in r.json()["detail"]
    r = _put(api, {"rig": "seed-a", "baseline_runs": [1, 99]})
    assert r.status_code == 422 and "[99]" in r.json()["detail"]
    assert _put(api, {"rig": "seed-a"}, machine_id=77).status_code == 404
    assert api.get("/api/v1/machines/77/model/versions").status_code == 404


def test_probe_angles_are_kept_per_version(api):
    """API 670 probes at +-45 deg from the vertical: the version keeps the angles, the next one (none
    given) is back to horizontal / vertical; the diagnosis job reads them (tests/jobs/test_diagnoser.py)."""
    r = _put(api, {"rig": "seed-a", "probe_angles_deg": [45, 135]})
    assert r.status_code == 200 and r.json()["probe_angles_deg"] == [45.0, 135.0], r.text
    assert _put(api, {"rig": "seed-a"}).json()["probe_angles_deg"] == [0.0, 90.0]
    vs = api.get("/api/v1/machines/1/model/versions").json()["items"]
    assert [v["probe_angles_deg"] for v in vs] == [[0.0, 90.0], [45.0, 135.0]]
