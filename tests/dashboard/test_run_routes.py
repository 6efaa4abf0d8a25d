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
