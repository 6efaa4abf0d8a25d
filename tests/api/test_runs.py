"""Runs and diagnoses on REST (issue #16), on SQLite and PostgreSQL: shapes, keyset paging, status and
cause filters, the report body, 404s naming the job's status, the fleet's last diagnosis, roles."""
from __future__ import annotations

from datetime import timedelta

import pytest

from service.store.partitions import forget_partitions
from service.store.runs import finite
from tests.helpers.diagnoses import NOW, T0, diagnosed, seed_job, seed_report, seed_run
from tests.helpers.store import db_url  # noqa: F401 (both databases for every test here)

S = 1_000_000_000


@pytest.fixture(autouse=True)
def _fresh_partitions():
    forget_partitions()


@pytest.fixture
def fleet(api):
    """mill-3: 5 runs (2 diagnosed preload then none... newest last), pump-2: anisotropy, fan-1: none;
    plus one run of each other status on mill-3. Returns {name: id}."""
    ids = {}
    with api.sessions() as s:
        runs = [seed_run(s, "plant", "mill-3", f"r{i}", t_start_ns=T0 + i * 100 * S, archived=i) for i in range(5)]
        diagnosed(s, runs[0], "none", 0.02, created_at=NOW)
        diagnosed(s, runs[1], "preload", 0.41, created_at=NOW + timedelta(minutes=5))
        seed_job(s, runs[2], "failed", attempts=3, error="record too short: 200 samples (need >= 1000)")
        seed_job(s, runs[3], "running")
        seed_job(s, runs[4], "queued", attempts=0)
        p = seed_run(s, "plant", "pump-2", "p0", t_start_ns=T0, state="coastdown", rpm=(100.0, 2900.0))
        diagnosed(s, p, "support_anisotropy", 0.33, created_at=NOW + timedelta(minutes=1))
        f0 = seed_run(s, "plant", "fan-1", "f0", t_start_ns=T0)
        f1 = seed_run(s, "plant", "fan-1", "f1", t_start_ns=T0 + 100 * S)
        diagnosed(s, f0, "preload", 0.2, created_at=NOW)
        diagnosed(s, f1, "none", 0.01, created_at=NOW + timedelta(minutes=2))  # fan-1 is healthy now
        seed_run(s, "plant", "idle-9", "i0", t_start_ns=T0, closed=False)  # never diagnosed
        s.commit()
        ids = {"mill": runs[0].machine_id, "pump": p.machine_id, "fan": f0.machine_id, "runs": [r.id for r in runs],
               "pump_run": p.id}
    return ids


def test_runs_of_a_machine_newest_first_with_status_cause_and_shape(api, fleet):
    r = api.get(f"/api/v1/machines/{fleet['mill']}/runs")
    assert r.status_code == 200, r.text
    page = r.json()
    assert page["next_cursor"] is None
    items = page["items"]
    assert [i["run_key"] for i in items] == ["r4", "r3", "r2", "r1", "r0"]
    assert [i["diagnosis"]["status"] for i in items] == ["queued", "running", "failed", "done", "done"]
    r1 = items[3]
    assert r1["diagnosis"]["cause"] == "preload" and r1["diagnosis"]["gain"] == pytest.approx(0.41)
    assert r1["diagnosis"]["report_id"] is not None and r1["diagnosis"]["finished_at"].endswith("Z")
    assert r1["site"] == "plant" and r1["machine"] == "mill-3" and r1["state"] == "startup" and r1["closed"] is True
    assert r1["t_start"] == "2027-01-15T08:01:40Z" and r1["t_start_ns"] == T0 + 100 * S
    assert r1["duration_s"] == pytest.approx(40.0) and r1["rpm_min"] == 300.0 and r1["rpm_max"] == 3600.0
    assert [i["n_windows"] for i in items] == [4, 3, 2, 1, 0]
    failed = items[2]["diagnosis"]
    assert failed["cause"] is None and failed["attempts"] == 3 and "too short" in failed["error"]
    assert items[0]["diagnosis"]["error"] is None


def test_keyset_pages_cover_every_run_once_and_bad_cursor_is_400(api, fleet):
    seen, cursor = [], None
    while True:
        params = {"limit": 2} | ({"cursor": cursor} if cursor else {})
        page = api.get(f"/api/v1/machines/{fleet['mill']}/runs", params=params).json()
        assert len(page["items"]) <= 2
        seen += [i["run_key"] for i in page["items"]]
        cursor = page["next_cursor"]
        if cursor is None:
            break
    assert seen == ["r4", "r3", "r2", "r1", "r0"]
    bad = api.get(f"/api/v1/machines/{fleet['mill']}/runs", params={"cursor": "yesterday"})
    assert bad.status_code == 400 and "cursor" in bad.json()["detail"]


def test_status_and_cause_filters(api, fleet):
    def keys(**params):
        return [i["run_key"] for i in api.get(f"/api/v1/machines/{fleet['mill']}/runs", params=params).json()["items"]]

    assert keys(status="done") == ["r1", "r0"]
    assert keys(status="failed") == ["r2"]
    assert keys(cause="preload") == ["r1"]
    assert keys(cause="looseness") == []
    idle = api.get("/api/v1/machines", params={}).json()["items"]
    idle_id = next(m["id"] for m in idle if m["name"] == "idle-9")
    assert [i["diagnosis"]["status"] for i in api.get(f"/api/v1/machines/{idle_id}/runs",
                                                      params={"status": "none"}).json()["items"]] == ["none"]
    assert api.get(f"/api/v1/machines/{fleet['mill']}/runs", params={"status": "maybe"}).status_code == 422


def test_one_run_and_404s(api, fleet):
    r = api.get(f"/api/v1/runs/{fleet['pump_run']}")
    assert r.status_code == 200
    assert r.json()["state"] == "coastdown" and r.json()["diagnosis"]["cause"] == "support_anisotropy"
    assert api.get("/api/v1/runs/999999").status_code == 404
    assert api.get("/api/v1/machines/999999/runs").status_code == 404
    assert "run 999999" in api.get("/api/v1/runs/999999/diagnosis").json()["detail"]


def test_diagnosis_body_and_404_naming_the_job_status(api, fleet):
    runs = fleet["runs"]
    r = api.get(f"/api/v1/runs/{runs[1]}/diagnosis")
    assert r.status_code == 200
    body = r.json()
    assert body["cause"] == "preload" and body["gain"] == pytest.approx(0.41)
    assert body["job"] == {"run_id": runs[1], "model_version": 1, "reference_run_id": None}
    assert body["curves"]["measured"]["amp_1x_m"] == [1e-6, None]
    assert int(r.headers["X-Report-Id"]) == api.get(f"/api/v1/runs/{runs[1]}").json()["diagnosis"]["report_id"]
    for run_id, status, words in ((runs[2], "failed", "too short"), (runs[3], "running", "running"),
                                  (runs[4], "queued", "queued")):
        r = api.get(f"/api/v1/runs/{run_id}/diagnosis")
        assert r.status_code == 404
        assert r.json()["status"] == status and words in r.json()["detail"] and f"run {run_id}" in r.json()["detail"]


def test_run_without_job_says_so(api, fleet):
    with api.sessions() as s:
        run = seed_run(s, "plant", "mill-3", "open", t_start_ns=T0 + 10_000 * S, closed=False)
        s.commit()
    r = api.get(f"/api/v1/runs/{run.id}/diagnosis")
    assert r.status_code == 404 and r.json()["status"] == "none" and "no diagnosis job" in r.json()["detail"]
    assert api.get(f"/api/v1/runs/{run.id}").json()["diagnosis"] == {
        "status": "none", "cause": None, "gain": None, "report_id": None, "finished_at": None, "attempts": 0,
        "error": None}


def test_report_without_job_still_counts_as_done(api, fleet):
    """A report written for a run without going through the queue (e.g. an engineer's re-run)."""
    with api.sessions() as s:
        run = seed_run(s, "plant", "pump-2", "manual", t_start_ns=T0 + 500 * S)
        rep = seed_report(s, run, "looseness", 0.5, created_at=NOW + timedelta(hours=1))
        s.commit()
    d = api.get(f"/api/v1/runs/{run.id}").json()["diagnosis"]
    assert d["status"] == "done" and d["cause"] == "looseness" and d["report_id"] == rep.id


def test_fleet_last_diagnosis_per_machine_and_cause_filter(api, fleet):
    r = api.get("/api/v1/fleet/diagnoses")
    assert r.status_code == 200
    last = {i["machine"]: i["last"] and i["last"]["cause"] for i in r.json()["items"]}
    assert last == {"fan-1": "none", "idle-9": None, "mill-3": "preload", "pump-2": "support_anisotropy"}
    item = next(i for i in r.json()["items"] if i["machine"] == "mill-3")["last"]
    assert item["run_key"] == "r1" and item["run_id"] == fleet["runs"][1] and item["model_version"] == 1
    assert item["created_at"] == "2027-01-15T09:05:00Z"

    def machines(cause):
        return [i["machine"] for i in api.get("/api/v1/fleet/diagnoses", params={"cause": cause}).json()["items"]]

    # fan-1 was named a preload once, but its LAST diagnosis is none
    assert machines("preload") == ["mill-3"]
    assert machines("none") == ["fan-1"]
    assert machines("support_anisotropy") == ["pump-2"]
    assert machines("rub") == []
    assert api.get("/api/v1/fleet/diagnoses", params={"site": "elsewhere"}).json()["items"] == []


def test_newest_report_wins_even_with_equal_times(api, fleet):
    """Two reports of one machine stored in the same microsecond: the later id is the last one."""
    with api.sessions() as s:
        run = seed_run(s, "plant", "pump-2", "p1", t_start_ns=T0 + 100 * S)
        diagnosed(s, run, "none", 0.0, created_at=NOW + timedelta(hours=2))
        run2 = seed_run(s, "plant", "pump-2", "p2", t_start_ns=T0 + 200 * S)
        diagnosed(s, run2, "rub", 0.3, created_at=NOW + timedelta(hours=2))
        s.commit()
    items = api.get("/api/v1/fleet/diagnoses", params={"cause": "rub"}).json()["items"]
    assert [i["machine"] for i in items] == ["pump-2"] and items[0]["last"]["run_key"] == "p2"


def test_every_route_needs_a_token_and_viewer_is_enough(api, fleet):
    paths = [f"/api/v1/machines/{fleet['mill']}/runs", f"/api/v1/runs/{fleet['pump_run']}",
             f"/api/v1/runs/{fleet['pump_run']}/diagnosis", "/api/v1/fleet/diagnoses"]
    for p in paths:
        assert api.client.get(p).status_code == 401, p
        assert api.client.get(p, headers={"Authorization": "Bearer pw_nope"}).status_code == 401, p
        assert api.get(p, role="viewer").status_code == 200, p
    for p in paths:  # read-only: nothing else is routed
        assert api.call("DELETE", p, role="admin").status_code == 405, p


def test_openapi_documents_the_routes():
    from service.api.app import create_app
    from service.api.settings import Settings

    spec = create_app(Settings(db_url="sqlite://", presence=False)).openapi()
    for path in ("/api/v1/machines/{machine_id}/runs", "/api/v1/runs/{run_id}", "/api/v1/runs/{run_id}/diagnosis",
                 "/api/v1/fleet/diagnoses", "/api/v1/stream/diagnoses"):
        op = spec["paths"][path]["get"]
        assert op.get("summary") and op.get("description"), path
    run = spec["components"]["schemas"]["RunOut"]["properties"]
    assert "rpm" in run["rpm_max"]["description"] and "UTC" in run["t_start"]["description"]
    assert "404" in spec["paths"]["/api/v1/runs/{run_id}/diagnosis"]["get"]["responses"]


def test_non_finite_floats_become_null():
    assert finite({"a": [1.0, float("nan"), {"b": float("inf")}], "c": "x"}) == {"a": [1.0, None, {"b": None}],
                                                                                 "c": "x"}
