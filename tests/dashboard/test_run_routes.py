"""Dashboard routes of the run page (run context, window lists, roles) over real HTTP."""
from __future__ import annotations

from datetime import datetime

import httpx


def _h(token):
    return {"Authorization": f"Bearer {token}"}


def _ns(iso: str) -> int:
    d = datetime.fromisoformat(iso.replace("Z", "+00:00"))
    return int(d.timestamp()) * 10**9 + d.microsecond * 1000


def test_run_context_has_machine_range_and_windows(server, tokens, store):
    runs = store["written"]["runs"]
    assert httpx.get(f"{server}/api/v1/dashboard/runs/{runs['r2']}").status_code == 401
    r = httpx.get(f"{server}/api/v1/dashboard/runs/99999", headers=_h(tokens["viewer"]))
    assert r.status_code == 404 and "run 99999" in r.text
    body = httpx.get(f"{server}/api/v1/dashboard/runs/{runs['r2']}", headers=_h(tokens["viewer"])).json()
    assert (body["site"], body["machine"], body["machine_id"]) == ("site-a", "pump-1", runs["machine_id"])
    assert body["run_key"] == "pump-1-r2" and body["state"] == "startup" and body["closed"] is True
    assert [w["id"] for w in body["windows"]] == runs["windows"]  # in time order
    assert [w["speed_rpm"] for w in body["windows"]] == [1000.0 + 800.0 * i for i in range(6)]
    assert {w["point"] for w in body["windows"]} == {"brg-right"}
    # the pole-history range covers every window start of the run and nothing of the next run
    assert _ns(body["t_start"]) <= min(w["t_ns"] for w in body["windows"])
    assert max(w["t_ns"] for w in body["windows"]) < _ns(body["t_end_query"]) <= max(w["t_ns"] for w in body["windows"]) + 10**6


def test_machine_windows_newest_first_and_limited(server, tokens, store):
    mid = store["written"]["runs"]["machine_id"]
    r = httpx.get(f"{server}/api/v1/dashboard/machines/{mid}/windows?limit=3", headers=_h(tokens["viewer"]))
    ws = r.json()["windows"]
    assert len(ws) == 3
    assert [w["t_ns"] for w in ws] == sorted((w["t_ns"] for w in ws), reverse=True)
    assert httpx.get(f"{server}/api/v1/dashboard/machines/99999/windows", headers=_h(tokens["viewer"])).status_code == 404
    assert httpx.get(f"{server}/api/v1/dashboard/machines/{mid}/windows?limit=0", headers=_h(tokens["viewer"])).status_code == 422


def test_me_says_who_may_change_a_model(server, tokens):
    want = {"viewer": False, "operator": False, "engineer": True}
    for role, can in want.items():
        me = httpx.get(f"{server}/api/v1/dashboard/me", headers=_h(tokens[role])).json()
        assert me["role"] == role and me["can_engineer"] is can


def test_run_page_data_path_on_postgresql(migrated_pg_database):
    """What the run page reads, on PostgreSQL: the run context, the pole history over exactly the
    run's range (this run's poles, none of the run before or after), its 1X series and its report."""
    from fastapi.testclient import TestClient

    from service.api.app import create_app
    from service.api.auth import create_token
    from service.api.settings import Settings
    from service.store.db import make_engine, session_factory
    from tests.dashboard.seed import seed_fleet
    from tests.dashboard.seed_runs import seed_runs

    engine = make_engine(migrated_pg_database)
    try:
        with session_factory(engine)() as s:
            written = seed_fleet(s)
            runs = seed_runs(s)
            tok = create_token(s, "viewer", "pg-viewer")
            s.commit()
        with TestClient(create_app(Settings(db_url=migrated_pg_database, presence=False))) as c:
            h = _h(tok)
            run = c.get(f"/api/v1/dashboard/runs/{runs['r2']}", headers=h).json()
            assert [w["id"] for w in run["windows"]] == runs["windows"]
            poles = c.get(f"/api/v1/machines/{run['machine_id']}/poles", headers=h,
                          params={"start": run["t_start"], "end": run["t_end_query"], "limit": 1000}).json()["items"]
            want = sorted((ch, p.f_hz) for ch, p in written["pump-1"]["r2"])
            assert sorted((p["channel"], p["f_hz"]) for p in poles) == want
            bode = c.get(f"/api/v1/runs/{runs['r2']}/bode", headers=h, params={"channel": "x", "order": 1}).json()
            assert [p["window_id"] for p in bode["points"]] == runs["windows"]
            body = c.get(f"/api/v1/runs/{runs['r2']}/diagnosis", headers=h).json()
            assert body["curves"] == runs["body"]["curves"] and body["cause"] == "preload"
            ws = c.get(f"/api/v1/dashboard/machines/{run['machine_id']}/windows?limit=2", headers=h).json()["windows"]
            assert ws[0]["t_ns"] > ws[1]["t_ns"]
    finally:
        engine.dispose()
