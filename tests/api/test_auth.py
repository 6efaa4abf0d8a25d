"""Roles and tokens: 401 without a token everywhere but /healthz, 403 for too small a role."""
from __future__ import annotations

import pytest
from sqlalchemy import select

from service.api.auth import hash_token
from service.store.models import ApiToken


def _routes(app):
    for path, ops in app.openapi()["paths"].items():
        for method in ops:
            yield method.upper(), path


def test_no_token_is_401_everywhere_but_healthz(api):
    paths = list(_routes(api.client.app))
    assert len(paths) > 8
    for method, path in paths:
        if path == "/healthz":
            continue
        url = path.replace("{", "").replace("}", "")  # ids become words: auth is checked before parsing matters
        url = "/".join("1" if seg.endswith("_id") else seg for seg in url.split("/"))
        r = api.client.request(method, url)
        assert r.status_code == 401, (method, path, r.status_code, r.text)
        assert r.headers.get("www-authenticate") == "Bearer"


def test_bad_and_revoked_tokens_are_401(api):
    assert api.client.get("/api/v1/machines", headers={"Authorization": "Bearer pw_nope"}).status_code == 401
    assert api.client.get("/api/v1/machines", headers={"Authorization": "Basic abc"}).status_code == 401
    created = api.post("/api/v1/tokens", role="admin", json={"role": "viewer", "name": "scada"})
    assert created.status_code == 201
    tok = created.json()["token"]
    assert api.client.get("/api/v1/machines", headers={"Authorization": f"Bearer {tok}"}).status_code == 200
    assert api.client.delete(f"/api/v1/tokens/{created.json()['id']}", headers=api.h("admin")).status_code == 200
    assert api.client.get("/api/v1/machines", headers={"Authorization": f"Bearer {tok}"}).status_code == 401


def test_tokens_are_stored_hashed(api):
    tok = api.post("/api/v1/tokens", role="admin", json={"role": "operator", "name": "op"}).json()["token"]
    with api.sessions() as s:
        rows = s.scalars(select(ApiToken)).all()
        assert all(tok != r.token_hash for r in rows)
        assert any(r.token_hash == hash_token(tok) for r in rows)
    listed = api.get("/api/v1/tokens", role="admin").text
    assert tok not in listed


@pytest.mark.parametrize("role", ["viewer", "operator", "engineer"])
def test_only_admin_manages_tokens(api, role):
    assert api.get("/api/v1/tokens", role=role).status_code == 403
    assert api.post("/api/v1/tokens", role=role, json={"role": "admin", "name": "x"}).status_code == 403


def test_metrics_need_a_token_and_count_requests(api):
    assert api.client.get("/metrics").status_code == 401
    api.get("/api/v1/machines")
    text = api.get("/metrics").text
    assert 'polewatch_http_requests_total{method="GET",route="/api/v1/machines",status="200"} 1' in text
    assert "polewatch_http_request_duration_seconds_bucket" in text


def test_body_limit_413(db_url, sessions):
    from fastapi.testclient import TestClient

    from service.api.app import create_app
    from service.api.auth import create_token
    from service.api.settings import Settings

    with sessions() as s:
        admin = create_token(s, "admin", "a")
    with TestClient(create_app(Settings(db_url=db_url, presence=False, max_body_bytes=200))) as c:
        h = {"Authorization": f"Bearer {admin}"}
        ok = c.post("/api/v1/tokens", headers=h, json={"role": "viewer", "name": "n"})
        assert ok.status_code == 201
        big = c.post("/api/v1/tokens", headers=h, json={"role": "viewer", "name": "n" * 300})
        assert big.status_code == 413 and "exceeds 200 bytes" in big.json()["detail"]

        def chunks():
            yield b'{"role": "viewer", '
            yield b'"name": "' + b"n" * 300 + b'"}'

        streamed = c.post("/api/v1/tokens", headers={**h, "Content-Type": "application/json"}, content=chunks())
        assert streamed.status_code == 413
