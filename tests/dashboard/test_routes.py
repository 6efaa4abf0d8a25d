"""Dashboard routes and static files over real HTTP (no browser needed)."""
from __future__ import annotations

import re

import httpx
import numpy as np

from service.api.dashboard import STATIC_DIR


def _h(token):
    return {"Authorization": f"Bearer {token}"}


def test_app_is_served_at_root_with_no_external_resources(server):
    r = httpx.get(server + "/")
    assert r.status_code == 200 and "text/html" in r.headers["content-type"]
    html = r.text
    assert 'src="dashboard.js"' in html
    # the plant has no internet: nothing may load from another host
    assert not re.search(r'(src|href)="(https?:)?//', html)
    js = httpx.get(server + "/dashboard.js")
    assert js.status_code == 200 and len(js.content) > 500_000  # Plotly is bundled
    assert b"plotly" in js.content[:400].lower()
    # (that nothing is fetched from elsewhere at run time is checked in the browser tests, which
    # abort and record every request that leaves 127.0.0.1)
    assert httpx.get(server + "/app.css").status_code == 200
    assert not (STATIC_DIR / "__init__.py").exists()  # no Python source under the static root


def test_polemap_returns_covariances_runs_classes_and_regions(server, tokens, store):
    mid = next(m["id"] for m in httpx.get(server + "/api/v1/machines", headers=_h(tokens["viewer"])).json()["items"]
               if m["name"] == "pump-1")
    assert httpx.get(f"{server}/api/v1/dashboard/machines/{mid}/polemap").status_code == 401
    assert httpx.get(f"{server}/api/v1/dashboard/machines/99999/polemap", headers=_h(tokens["viewer"])).status_code == 404
    body = httpx.get(f"{server}/api/v1/dashboard/machines/{mid}/polemap", headers=_h(tokens["viewer"])).json()
    written = store["written"]["pump-1"]
    seeded = written["r1"] + written["r2"]
    assert len(body["poles"]) >= len(seeded)
    by_key = {(p["channel"], round(p["f_hz"], 9)): p for p in body["poles"]}
    for ch, p in seeded:
        got = by_key[(ch, round(p.f_hz, 9))]
        np.testing.assert_allclose(got["cov_fz"], p.cov_fz, rtol=1e-12)
        np.testing.assert_allclose(got["cov_z"], p.cov_z, rtol=1e-12)
        assert got["state"] == "startup" and got["run_id"] is not None
    assert {r["key"] for r in body["runs"]} >= {"pump-1-r1", "pump-1-r2"}
    assert [c["name"] for c in body["classes"]] == ["healthy"]
    assert any(r["name"] == "rub region" and r["shape"] == "ellipse" for r in body["regions"])
    # newest-N limit keeps the newest poles
    few = httpx.get(f"{server}/api/v1/dashboard/machines/{mid}/polemap?limit=4", headers=_h(tokens["viewer"])).json()
    assert len(few["poles"]) == 4
    assert [p["t_ns"] for p in few["poles"]] == sorted(p["t_ns"] for p in body["poles"])[-4:]


def test_me_reports_the_role(server, tokens):
    for role, can in (("viewer", False), ("operator", True), ("engineer", True)):
        me = httpx.get(server + "/api/v1/dashboard/me", headers=_h(tokens[role])).json()
        assert me == {"name": f"{role}-user", "role": role, "can_ack": can, "can_engineer": role == "engineer"}


def test_live_without_zenoh_says_why(server, tokens):
    mid = httpx.get(server + "/api/v1/machines", headers=_h(tokens["viewer"])).json()["items"][0]["id"]
    body = httpx.get(f"{server}/api/v1/dashboard/machines/{mid}/live", headers=_h(tokens["viewer"])).json()
    assert body["available"] is False and "Zenoh" in body["reason"]
