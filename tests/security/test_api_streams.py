"""Stream credentials on a real `polewatch serve` process: tickets instead of tokens in URLs, streams
that end on revocation and expiry, token expiry and last use, and an access log without credentials."""
from __future__ import annotations

import subprocess
import sys
import threading
from datetime import UTC, datetime, timedelta

import httpx
import pytest
from sqlalchemy import create_engine, select, update
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect as ws_connect

from service.api.auth import hash_token
from service.store.models import ApiToken, StreamTicket

from .apiproc import ROOT, sse_lines, start_api, stop_api, wait_until

SSE = "/api/v1/stream/alarms"


@pytest.fixture(scope="module")
def api(tmp_path_factory):
    a = start_api(tmp_path_factory.mktemp("api-streams"))
    yield a
    stop_api(a)


def _ws_url(api, query: str) -> str:
    return api.base.replace("http://", "ws://") + f"{SSE}/ws?{query}"


def _new_token(api, role: str = "viewer", **extra) -> tuple[int, str]:
    r = httpx.post(f"{api.base}/api/v1/tokens", headers=api.h("admin"), json={"role": role, "name": "t", **extra})
    assert r.status_code == 201, r.text
    return r.json()["id"], r.json()["token"]


def _first_line(api, params=None, headers=None) -> tuple[int, str | None]:
    with httpx.stream("GET", f"{api.base}{SSE}", params=params, headers=headers, timeout=10) as r:
        if r.status_code != 200:
            r.read()
            return r.status_code, r.text
        return 200, next(sse_lines(r))[1]


def test_a_token_in_the_url_is_refused_and_a_ticket_opens_exactly_one_stream(api):
    status, body = _first_line(api, params={"access_token": api.tokens["viewer"]})
    assert status == 401 and "ticket" in body
    ticket = api.ticket()
    status, first = _first_line(api, params={"ticket": ticket})
    assert status == 200 and "alarm stream" in first
    assert _first_line(api, params={"ticket": ticket})[0] == 401  # replayed
    assert _first_line(api, params={"ticket": "pwt_" + "x" * 43})[0] == 401  # invented
    # WebSocket: the same rules
    with pytest.raises(InvalidStatus) as exc:
        ws_connect(_ws_url(api, f"access_token={api.tokens['viewer']}"), open_timeout=10)
    assert exc.value.response.status_code == 401
    ticket = api.ticket()
    with ws_connect(_ws_url(api, f"ticket={ticket}"), open_timeout=10):
        pass
    with pytest.raises(InvalidStatus) as exc:
        ws_connect(_ws_url(api, f"ticket={ticket}"), open_timeout=10)
    assert exc.value.response.status_code == 401


def test_an_expired_ticket_is_refused(api):
    ticket = api.ticket()
    engine = create_engine(api.db_url)
    with engine.begin() as c:
        c.execute(update(StreamTicket).where(StreamTicket.ticket_hash == hash_token(ticket))
                  .values(expires_at=datetime.now(UTC) - timedelta(seconds=1)))
    engine.dispose()
    assert _first_line(api, params={"ticket": ticket})[0] == 401


def _follow_sse(api, headers, seen: list, done: threading.Event) -> None:
    try:
        with httpx.stream("GET", f"{api.base}{SSE}", headers=headers, timeout=httpx.Timeout(30, read=30)) as r:
            seen.append(("status", str(r.status_code)))
            for item in sse_lines(r):
                seen.append(item)
    except httpx.HTTPError as exc:
        seen.append(("error", type(exc).__name__))
    finally:
        done.set()


def _follow_ws(url: str, result: dict, opened: threading.Event) -> None:
    try:
        with ws_connect(url, open_timeout=10) as ws:
            opened.set()
            while True:
                ws.recv(timeout=30)
    except ConnectionClosed as exc:
        result["code"] = exc.rcvd.code if exc.rcvd else None
    except TimeoutError:
        result["code"] = "timeout"
    finally:
        opened.set()


@pytest.mark.parametrize("how", ["api", "cli"])
def test_revocation_ends_open_streams(api, how):
    token_id, token = _new_token(api)
    seen: list = []
    sse_done = threading.Event()
    threading.Thread(target=_follow_sse, args=(api, {"Authorization": f"Bearer {token}"}, seen, sse_done),
                     daemon=True).start()
    ws_result: dict = {}
    ws_open = threading.Event()
    ticket = httpx.post(f"{api.base}/api/v1/stream/tickets", headers={"Authorization": f"Bearer {token}"}).json()["ticket"]
    threading.Thread(target=_follow_ws, args=(_ws_url(api, f"ticket={ticket}"), ws_result, ws_open), daemon=True).start()
    assert wait_until(lambda: any(f == "" and "alarm stream" in v for f, v in seen)), seen  # SSE open
    assert ws_open.wait(10) and "code" not in ws_result
    if how == "api":
        assert httpx.delete(f"{api.base}/api/v1/tokens/{token_id}", headers=api.h("admin")).status_code == 200
    else:  # another process revokes: no wake-up, the streams find out at their next read
        subprocess.run([sys.executable, "-m", "polewatch.cli", "token", "revoke", str(token_id), "--db", api.db_url],
                       cwd=ROOT, check=True, capture_output=True, timeout=60)
    assert sse_done.wait(20), seen
    assert ("event", "revoked") in seen, seen
    assert wait_until(lambda: "code" in ws_result), ws_result
    assert ws_result["code"] == 4401


def test_a_token_expires_and_its_last_use_is_written(api):
    out = subprocess.run([sys.executable, "-m", "polewatch.cli", "token", "create", "--role", "viewer",
                          "--name", "short", "--expires-in", "3s", "--db", api.db_url],
                         cwd=ROOT, check=True, capture_output=True, text=True, timeout=60)
    token = out.stdout.strip().splitlines()[-1]
    h = {"Authorization": f"Bearer {token}"}
    assert httpx.get(f"{api.base}/api/v1/machines", headers=h).status_code == 200
    engine = create_engine(api.db_url)
    with engine.connect() as c:
        row = c.execute(select(ApiToken.last_used_at, ApiToken.expires_at)
                        .where(ApiToken.token_hash == hash_token(token))).one()
    engine.dispose()
    assert row.last_used_at is not None and row.expires_at is not None
    assert wait_until(lambda: httpx.get(f"{api.base}/api/v1/machines", headers=h).status_code == 401, 20)


def test_a_last_event_id_beyond_int64_is_a_400_not_a_traceback(api):
    r = httpx.get(f"{api.base}{SSE}", headers={**api.h(), "Last-Event-ID": str(2**64)}, timeout=10)
    assert r.status_code == 400 and "Last-Event-ID" in r.json()["detail"]
    assert "Traceback" not in api.log_text()


def test_the_access_log_shows_no_credential(api):
    """Last in this module: every request above (tokens in URLs, tickets, WebSockets) is in the log."""
    ticket = api.ticket()
    _first_line(api, params={"ticket": ticket})
    _first_line(api, params={"access_token": api.tokens["admin"]})
    log = api.log_text()
    assert "ticket=***" in log and "access_token=***" in log  # the lines are there, credentials masked
    assert "WebSocket" in log
    for token in api.tokens.values():
        assert token not in log
    assert ticket not in log
    assert "pwt_" not in log.replace("pwt_***", "")
