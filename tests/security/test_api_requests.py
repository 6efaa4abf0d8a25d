"""Request-level attacks on a real `polewatch serve` process: non-finite numbers, slow and large bodies,
SQL in error bodies, the dashboard's headers."""
from __future__ import annotations

import os
import socket
import time

import httpx
import pytest
from fastapi import Request

from .apiproc import start_api, stop_api

BODY_TIMEOUT_S = 2.0


@pytest.fixture(scope="module")
def api(tmp_path_factory):
    a = start_api(tmp_path_factory.mktemp("api-requests"), "--body-timeout", str(BODY_TIMEOUT_S), "--max-body", "65536")
    yield a
    stop_api(a)


def _post_raw(api, path: str, raw: str, role: str = "engineer") -> httpx.Response:
    return httpx.post(f"{api.base}{path}", content=raw.encode(), timeout=10,
                      headers={**api.h(role), "Content-Type": "application/json"})


RULE = '{"name": "zeta floor", "spec": {"kind": "damping_floor", "mode": 1, "alert": %s, "danger": 0.01}}'


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity", "1e999", "-1e400"])
def test_non_finite_numbers_are_a_422_naming_the_field(api, literal):
    r = _post_raw(api, "/api/v1/rules", RULE % literal)
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"] == ["body", "spec", "alert"]
    r = _post_raw(api, "/api/v1/alarms/1/shelve", f'{{"duration_s": {literal}, "comment": "x"}}', role="operator")
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "duration_s"], r.text
    cls = (f'{{"name": "c", "features": ["f_hz", "zeta"], "mean": [40.0, {literal}], "cov": [[1.0, 0.0], [0.0, 1.0]], '
           '"n": 10}')
    r = _post_raw(api, "/api/v1/classes", cls)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "mean", 1], r.text


@pytest.mark.parametrize("literal", ["nan", "inf", "-Infinity", "1e999"])
def test_non_finite_query_numbers_are_a_422_naming_the_parameter(api, literal):
    r = httpx.get(f"{api.base}/api/v1/machines/1/poles", params={"speed_min_rpm": literal}, headers=api.h(), timeout=10)
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"] == ["query", "speed_min_rpm"]
    ok = httpx.get(f"{api.base}/api/v1/machines/1/poles", params={"speed_min_rpm": "100"}, headers=api.h(), timeout=10)
    assert ok.status_code in (200, 404), ok.text  # no such machine yet is a 404, never a 5xx


def test_the_same_body_with_finite_numbers_is_accepted(api):
    r = _post_raw(api, "/api/v1/rules", RULE % "0.03")
    assert r.status_code == 201, r.text


def _raw_request(api, head: str, body: bytes = b"") -> socket.socket:
    host, port = api.base.removeprefix("http://").split(":")
    s = socket.create_connection((host, int(port)), timeout=BODY_TIMEOUT_S * 10)
    s.sendall(head.encode() + body)
    return s


def _status(s: socket.socket) -> int:
    data = b""
    while b"\r\n" not in data:
        chunk = s.recv(4096)
        if not chunk:
            break
        data += chunk
    return int(data.split(b" ", 2)[1])


def test_a_body_without_a_token_is_refused_before_it_is_read(api):
    head = ("POST /api/v1/rules HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
            "Content-Length: 60000\r\n\r\n")
    s = _raw_request(api, head)  # not a byte of the body is sent
    try:
        assert _status(s) == 401
    finally:
        s.close()
    s = _raw_request(api, head.replace("Host: x", "Host: x\r\nAuthorization: Bearer pw_" + "A" * 43))
    try:
        assert _status(s) == 401  # a made-up token is no better
    finally:
        s.close()


def test_a_slow_body_is_cut_off_at_the_deadline(api):
    head = (f"POST /api/v1/rules HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {api.tokens['engineer']}\r\n"
            "Content-Type: application/json\r\nContent-Length: 60000\r\n\r\n")
    s = _raw_request(api, head, b'{"name": "')
    try:
        t0 = time.monotonic()
        assert _status(s) == 408
        # the deadline is the server's, not this test's socket timeout
        assert time.monotonic() - t0 < BODY_TIMEOUT_S * 10
    finally:
        s.close()
    r = httpx.get(f"{api.base}/healthz", timeout=10)  # the server serves on
    assert r.status_code == 200


def test_an_oversized_body_is_a_413(api):
    r = httpx.post(f"{api.base}/api/v1/rules", content=b"x" * 70000, timeout=10,
                   headers={**api.h("engineer"), "Content-Type": "application/json"})
    assert r.status_code == 413


def test_the_dashboard_and_api_carry_the_security_headers(api):
    for path in ("/", "/dashboard.js", "/healthz"):
        r = httpx.get(f"{api.base}{path}", timeout=10)
        assert r.status_code == 200, path
        assert r.headers["x-content-type-options"] == "nosniff"
        csp = r.headers["content-security-policy"]
        assert "frame-ancestors 'none'" in csp and "script-src 'self'" in csp and "unsafe-eval" not in csp
        assert r.headers["x-frame-options"] == "DENY"


PG = os.environ.get("POLEWATCH_TEST_PG_URL")


@pytest.mark.skipif(not PG, reason="set POLEWATCH_TEST_PG_URL: PostgreSQL's DataError carries the statement")
def test_a_database_error_body_carries_no_sql(tmp_path):
    """A real DataError from PostgreSQL through the API's handler: the body names the problem only."""
    from fastapi.testclient import TestClient
    from sqlalchemy import text

    from service.api.app import create_app
    from service.api.db import get_database
    from service.api.settings import Settings
    from tests.pgfixture import create_database, drop_database

    url = create_database(PG)
    try:
        app = create_app(Settings(db_url=url, presence=False))

        @app.get("/api/v1/_probe")
        def probe(request: Request) -> dict:  # a route that overflows an INTEGER
            with get_database(request).session() as s:
                s.execute(text("SELECT CAST(:v AS integer) AS secret_column"), {"v": 2**40})
            return {}

        app.router.routes.insert(0, app.router.routes.pop())  # before the dashboard's catch-all mount
        with TestClient(app) as client:
            r = client.get("/api/v1/_probe")
    finally:
        drop_database(PG, url)
    assert r.status_code == 400
    body = r.text
    assert "out of range" in body
    assert "SELECT" not in body and "secret_column" not in body and str(2**40) not in body
