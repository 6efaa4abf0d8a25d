"""Live alarm streams over a real uvicorn server: SSE resume exactly once, WebSocket, Zenoh wake-up."""
from __future__ import annotations

import threading

import httpx
import pytest
from starlette.testclient import WebSocketDenialResponse

from schemas import keys
from schemas.bus import free_tcp_port, open_session
from service.alarms import store as alarm_store
from service.api.settings import Settings
from tests.api.conftest import DAMPING_RULE, _tokens, feed
from tests.api.live import serve, sse_messages


def _alarm_events(sessions) -> list[int]:
    with sessions() as s:
        return [e.id for e in alarm_store.list_events(s)]


def _next_alarms(messages, n: int) -> list:
    out = []
    for m in messages:
        if m.event == "alarm":
            out.append(m)
            if len(out) == n:
                return out
    raise AssertionError(f"stream ended after {len(out)} of {n} events")


def _until_open(messages) -> str:
    """Skip to the stream's opening comment (the cursor is fixed from then on)."""
    for m in messages:
        if m.comment and m.comment.startswith("polewatch alarm stream"):
            return m.comment
    raise AssertionError("no opening comment")


def _toggle(sessions, seq: int) -> None:
    """Window seq: zeta below the floor on odd seq, healthy on even seq (activate / clear)."""
    feed(sessions, seq, 0.02 if seq % 2 else 0.05)


@pytest.fixture
def ruled(db_url, sessions):
    tokens = _tokens(sessions)
    feed(sessions, 0, 0.05)
    with sessions() as s:
        from schemas.alarms import AlarmRuleIn

        alarm_store.create_rule(s, AlarmRuleIn.model_validate(DAMPING_RULE))
        s.commit()
    return tokens


def test_sse_resume_delivers_missed_alarms_exactly_once(db_url, sessions, ruled):
    h = {"Authorization": f"Bearer {ruled['viewer']}"}
    with serve(Settings(db_url=db_url, presence=False, stream_poll_s=0.1)) as (base, _app):
        with httpx.Client(base_url=base, timeout=20) as http:
            received = []
            with http.stream("GET", "/api/v1/stream/alarms", headers=h) as r:
                assert r.status_code == 200 and r.headers["content-type"].startswith("text/event-stream")
                msgs = sse_messages(r)
                _until_open(msgs)
                for seq in (1, 2, 3):
                    _toggle(sessions, seq)
                received += _next_alarms(msgs, 3)
            last = received[-1].id
            # disconnected: the worker goes on writing events
            for seq in (4, 5, 6, 7):
                _toggle(sessions, seq)
            missed = [i for i in _alarm_events(sessions) if i > int(last)]
            assert len(missed) == 4
            with http.stream("GET", "/api/v1/stream/alarms", headers={**h, "Last-Event-ID": last}) as r:
                msgs = sse_messages(r)
                assert _until_open(msgs).endswith(f"after id {last}")
                again = _next_alarms(msgs, 4)
                assert [int(m.id) for m in again] == missed
                _toggle(sessions, 8)  # a live one after the backlog: proves nothing was repeated in between
                received += again + _next_alarms(msgs, 1)
    ids = [int(m.id) for m in received]
    assert ids == _alarm_events(sessions)[-len(ids):] and len(ids) == len(set(ids)) == 8
    events = [m.json() for m in received]
    assert [e["event"] for e in events] == ["activate", "clear"] * 4
    assert all(e["machine"] == "pump1" and e["rule_name"] == "zeta floor" for e in events)


def test_sse_auth_and_bad_cursor(db_url, sessions, ruled):
    _toggle(sessions, 1)
    with serve(Settings(db_url=db_url, presence=False)) as (base, _app):
        with httpx.Client(base_url=base, timeout=10) as http:
            assert http.get("/api/v1/stream/alarms").status_code == 401
            bad = http.get("/api/v1/stream/alarms", headers={"Authorization": f"Bearer {ruled['viewer']}",
                                                             "Last-Event-ID": "yesterday"})
            assert bad.status_code == 400
            # browsers: a single-use ticket in the query string (never the token: docs/security.md)
            ticket = http.post("/api/v1/stream/tickets", headers={"Authorization": f"Bearer {ruled['viewer']}"}).json()
            with http.stream("GET", "/api/v1/stream/alarms", params={"ticket": ticket["ticket"],
                                                                     "last_event_id": 0}) as r:
                assert r.status_code == 200
                first = _next_alarms(sse_messages(r), 1)[0]
                assert int(first.id) == _alarm_events(sessions)[0]


def test_zenoh_message_wakes_the_stream(db_url, sessions, ruled):
    """Poll period 60 s: only the Zenoh wake-up can deliver the event before the read timeout."""
    port = free_tcp_port()
    settings = Settings(db_url=db_url, stream_poll_s=60, zenoh_listen=[f"tcp/127.0.0.1:{port}"])
    with serve(settings) as (base, _app):
        worker_bus = open_session("peer", connect=[f"tcp/127.0.0.1:{port}"])
        try:
            with httpx.Client(base_url=base, timeout=httpx.Timeout(20, read=20)) as http:
                h = {"Authorization": f"Bearer {ruled['viewer']}"}
                with http.stream("GET", "/api/v1/stream/alarms", headers=h) as r:
                    msgs = sse_messages(r)
                    _until_open(msgs)
                    events = feed(sessions, 1, 0.02)  # another process wrote it: no local notify
                    # Zenoh does not queue for a subscriber it has not met yet: say it until heard.
                    stop = threading.Event()

                    def announce():
                        while not stop.wait(0.3):
                            worker_bus.put(keys.alarms_key("plant", "pump1"), events[0].model_dump_json())

                    t = threading.Thread(target=announce, daemon=True)
                    t.start()
                    try:
                        got = _next_alarms(msgs, 1)[0]
                    finally:
                        stop.set()
                        t.join()
                    assert int(got.id) == events[0].id
        finally:
            worker_bus.close()


def test_websocket_replays_then_follows(api):
    feed(api.sessions, 0, 0.05)
    assert api.post("/api/v1/rules", role="engineer", json=DAMPING_RULE).status_code == 201
    first = feed(api.sessions, 1, 0.02)
    ticket = api.post("/api/v1/stream/tickets", role="viewer").json()["ticket"]
    url = f"/api/v1/stream/alarms/ws?last_event_id=0&ticket={ticket}"
    with api.client.websocket_connect(url) as ws:
        msg = ws.receive_json()
        assert msg["type"] == "alarm" and msg["event"]["id"] == first[0].id
        later = feed(api.sessions, 2, 0.05)
        msg = ws.receive_json()
        assert msg["event"]["id"] == later[0].id and msg["event"]["event"] == "clear"


def test_websocket_without_token_is_refused(api):
    with pytest.raises(WebSocketDenialResponse) as exc:
        with api.client.websocket_connect("/api/v1/stream/alarms/ws"):
            pass
    assert exc.value.status_code == 401
