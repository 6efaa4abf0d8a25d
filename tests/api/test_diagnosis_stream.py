"""Live diagnoses (issue #16) on SQLite and PostgreSQL: SSE resume by report id exactly once over a real
uvicorn server, tickets and bad cursors, the machine filter, and the WebSocket replaying then following."""
from __future__ import annotations

from datetime import timedelta

import httpx
import pytest

from service.api.settings import Settings
from service.store.partitions import forget_partitions
from tests.api.conftest import _tokens
from tests.api.live import serve, sse_messages
from tests.helpers.diagnoses import NOW, T0, diagnosed, seed_run
from tests.helpers.store import db_url  # noqa: F401 (both databases for every test here)

S = 1_000_000_000
CAUSES = ["none", "preload", "support_anisotropy", "none", "looseness", "none", "rub", "none"]


@pytest.fixture(autouse=True)
def _fresh_partitions():
    forget_partitions()


def _diagnose(sessions, k: int, machine: str = "mill-3") -> int:
    """Run k of ``machine`` closed and diagnosed with CAUSES[k] (what a diagnoser commits); its report id."""
    with sessions() as s:
        run = seed_run(s, "plant", machine, f"r{k}", t_start_ns=T0 + k * 100 * S)
        rep = diagnosed(s, run, CAUSES[k], 0.1 * k, created_at=NOW + timedelta(minutes=k))
        s.commit()
        return rep.id


def _until_open(messages) -> str:
    for m in messages:
        if m.comment and m.comment.startswith("polewatch diagnosis stream"):
            return m.comment
    raise AssertionError("no opening comment")


def _next(messages, n: int) -> list:
    out = []
    for m in messages:
        if m.event == "diagnosis":
            out.append(m)
            if len(out) == n:
                return out
    raise AssertionError(f"stream ended after {len(out)} of {n} diagnoses")


def test_sse_resume_by_report_id_misses_nothing_and_repeats_nothing(db_url, sessions):  # noqa: F811
    tokens = _tokens(sessions)
    h = {"Authorization": f"Bearer {tokens['viewer']}"}
    before = _diagnose(sessions, 0)  # stored before anyone listened: a stream without a cursor skips it
    with serve(Settings(db_url=db_url, presence=False, stream_poll_s=0.1)) as (base, _app):
        with httpx.Client(base_url=base, timeout=20) as http:
            with http.stream("GET", "/api/v1/stream/diagnoses", headers=h) as r:
                assert r.status_code == 200 and r.headers["content-type"].startswith("text/event-stream")
                msgs = sse_messages(r)
                assert _until_open(msgs).endswith(f"after id {before}")
                live = [_diagnose(sessions, k) for k in (1, 2, 3)]
                got = _next(msgs, 3)
            assert [int(m.id) for m in got] == live
            first = got[0].json()
            assert first["cause"] == "preload" and first["machine"] == "mill-3" and first["site"] == "plant"
            assert first["run_key"] == "r1" and first["gain"] == pytest.approx(0.1) and first["model_version"] == 1
            assert first["created_at"] == "2027-01-15T09:01:00Z"
            # disconnected: the diagnosers go on
            missed = [_diagnose(sessions, k) for k in (4, 5, 6)]
            with http.stream("GET", "/api/v1/stream/diagnoses", headers={**h, "Last-Event-ID": got[-1].id}) as r:
                msgs = sse_messages(r)
                assert _until_open(msgs).endswith(f"after id {got[-1].id}")
                again = _next(msgs, 3)
                assert [int(m.id) for m in again] == missed
                later = _diagnose(sessions, 7)  # a live one after the backlog: nothing repeated in between
                assert [int(m.id) for m in _next(msgs, 1)] == [later]
            assert [m.json()["cause"] for m in again] == ["looseness", "none", "rub"]
            # last_event_id=0 replays all, the first one too
            ticket = http.post("/api/v1/stream/tickets", headers=h).json()["ticket"]
            with http.stream("GET", "/api/v1/stream/diagnoses", params={"ticket": ticket, "last_event_id": 0}) as r:
                assert [int(m.id) for m in _next(sse_messages(r), 8)] == [before, *live, *missed, later]


def test_sse_auth_bad_cursor_and_machine_filter(db_url, sessions):  # noqa: F811
    tokens = _tokens(sessions)
    h = {"Authorization": f"Bearer {tokens['viewer']}"}
    mill = _diagnose(sessions, 1)
    pump = _diagnose(sessions, 2, machine="pump-2")
    with sessions() as s:
        from service.store.machines import find_machine

        pump_id = find_machine(s, "plant", "pump-2")
    with serve(Settings(db_url=db_url, presence=False, stream_poll_s=0.1)) as (base, _app):
        with httpx.Client(base_url=base, timeout=20) as http:
            assert http.get("/api/v1/stream/diagnoses").status_code == 401
            assert http.get("/api/v1/stream/diagnoses", params={"access_token": tokens["viewer"]}).status_code == 401
            assert http.get("/api/v1/stream/diagnoses", headers={**h, "Last-Event-ID": "yesterday"}).status_code == 400
            ticket = http.post("/api/v1/stream/tickets", headers=h).json()["ticket"]
            with http.stream("GET", "/api/v1/stream/diagnoses",
                             params={"ticket": ticket, "last_event_id": 0, "machine_id": pump_id}) as r:
                msgs = sse_messages(r)
                assert [int(m.id) for m in _next(msgs, 1)] == [pump]
                _diagnose(sessions, 3)  # mill-3: filtered out
                nxt = _diagnose(sessions, 4, machine="pump-2")
                assert [int(m.id) for m in _next(msgs, 1)] == [nxt]
            used = http.get("/api/v1/stream/diagnoses", params={"ticket": ticket})
            assert used.status_code == 401, "a ticket opens one stream only"
    assert mill < pump


def test_websocket_replays_then_follows(api):
    first = _diagnose(api.sessions, 1)
    ticket = api.post("/api/v1/stream/tickets").json()["ticket"]
    with api.client.websocket_connect(f"/api/v1/ws/diagnoses?last_event_id=0&ticket={ticket}") as ws:
        msg = ws.receive_json()
        assert msg["type"] == "diagnosis" and msg["diagnosis"]["id"] == first
        assert msg["diagnosis"]["cause"] == "preload"
        later = _diagnose(api.sessions, 2)
        msg = ws.receive_json()
        assert msg["diagnosis"]["id"] == later and msg["diagnosis"]["cause"] == "support_anisotropy"


def test_websocket_refuses_a_missing_or_used_ticket(api):
    from starlette.testclient import WebSocketDenialResponse

    with pytest.raises(WebSocketDenialResponse) as e:
        with api.client.websocket_connect("/api/v1/ws/diagnoses"):
            pass
    assert e.value.status_code == 401
    ticket = api.post("/api/v1/stream/tickets").json()["ticket"]
    with api.client.websocket_connect(f"/api/v1/ws/diagnoses?ticket={ticket}"):
        pass
    with pytest.raises(WebSocketDenialResponse):
        with api.client.websocket_connect(f"/api/v1/ws/diagnoses?ticket={ticket}"):
            pass
