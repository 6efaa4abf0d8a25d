"""Alarms through the API, driven by the real alarm engine on stored windows (as the worker does)."""
from __future__ import annotations

from tests.api.conftest import DAMPING_RULE, feed


def _rule_and_alarm(api) -> int:
    feed(api.sessions, 0, 0.05)  # creates the machine
    r = api.post("/api/v1/rules", role="engineer", json=DAMPING_RULE)
    assert r.status_code == 201, r.text
    events = feed(api.sessions, 1, 0.02)  # below the 0.03 alert floor
    assert [e.event for e in events] == ["activate"]
    return events[0].alarm_id


def test_active_alarm_shows_in_lists_and_state(api):
    alarm_id = _rule_and_alarm(api)
    active = api.get("/api/v1/alarms/active").json()["items"]
    assert [(a["id"], a["state"], a["level"]) for a in active] == [(alarm_id, "unack", "alert")]
    one = api.get(f"/api/v1/alarms/{alarm_id}").json()
    assert one["rule_name"] == "zeta floor" and one["value"] == 0.02
    mid = one["machine_id"]
    st = api.get(f"/api/v1/machines/{mid}/state").json()
    assert st["status"] == "alert" and st["worst_alarm"]["alarm_id"] == alarm_id
    assert st["unacknowledged_alarms"] == 1
    feed(api.sessions, 2, 0.005)  # escalates to danger
    st = api.get(f"/api/v1/machines/{mid}/state").json()
    assert st["status"] == "danger" and st["worst_alarm"]["level"] == "danger"
    assert api.get("/api/v1/alarms", params={"state": ["ack"]}).json()["items"] == []


def test_viewer_cannot_acknowledge_operator_can_idempotently(api):
    alarm_id = _rule_and_alarm(api)
    r = api.post(f"/api/v1/alarms/{alarm_id}/ack", role="viewer")
    assert r.status_code == 403
    assert api.get(f"/api/v1/alarms/{alarm_id}").json()["state"] == "unack"
    r = api.post(f"/api/v1/alarms/{alarm_id}/ack", role="operator", json={"comment": "seen"})
    assert r.status_code == 200
    body = r.json()
    assert body["alarm"]["state"] == "ack" and body["alarm"]["acked_by"] == "test-operator"
    assert [e["event"] for e in body["events"]] == ["ack"] and body["events"][0]["comment"] == "seen"
    again = api.post(f"/api/v1/alarms/{alarm_id}/ack", role="operator")
    assert again.status_code == 200 and again.json()["events"] == [] and again.json()["alarm"]["state"] == "ack"
    assert api.post("/api/v1/alarms/999999/ack", role="operator").status_code == 404


def test_shelve_and_unshelve(api):
    alarm_id = _rule_and_alarm(api)
    assert api.post(f"/api/v1/alarms/{alarm_id}/shelve", role="viewer", json={"duration_s": 60}).status_code == 403
    assert api.post(f"/api/v1/alarms/{alarm_id}/shelve", role="operator", json={"duration_s": -1}).status_code == 422
    r = api.post(f"/api/v1/alarms/{alarm_id}/shelve", role="operator", json={"duration_s": 600})
    assert r.status_code == 200 and r.json()["alarm"]["state"] == "shelved"
    assert api.get("/api/v1/alarms/active").json()["items"] == []
    r = api.post(f"/api/v1/alarms/{alarm_id}/unshelve", role="operator")
    assert r.json()["alarm"]["state"] == "unack"  # the condition still holds


def test_event_log_cursor(api):
    alarm_id = _rule_and_alarm(api)
    api.post(f"/api/v1/alarms/{alarm_id}/ack", role="operator")
    feed(api.sessions, 2, 0.05)  # back to normal
    all_ = api.get("/api/v1/alarms/events").json()
    ids = [e["id"] for e in all_["items"]]
    assert [e["event"] for e in all_["items"]] == ["activate", "ack", "clear"]
    assert ids == sorted(ids) and all_["next_cursor"] is None
    page = api.get("/api/v1/alarms/events", params={"limit": 2}).json()
    assert [e["id"] for e in page["items"]] == ids[:2] and page["next_cursor"] == ids[1]
    rest = api.get("/api/v1/alarms/events", params={"after_id": page["next_cursor"]}).json()
    assert [e["id"] for e in rest["items"]] == ids[2:]


def test_rules_crud_needs_engineer(api):
    feed(api.sessions, 0, 0.05)
    assert api.post("/api/v1/rules", role="operator", json=DAMPING_RULE).status_code == 403
    created = api.post("/api/v1/rules", role="engineer", json=DAMPING_RULE).json()
    rid = created["id"]
    assert [r["id"] for r in api.get("/api/v1/rules").json()] == [rid]
    changed = {**DAMPING_RULE, "enabled": False}
    r = api.call("PUT", f"/api/v1/rules/{rid}", role="engineer", json=changed)
    assert r.status_code == 200 and r.json()["enabled"] is False
    assert api.get("/api/v1/rules", params={"enabled": True}).json() == []
    bad = {"name": "x", "spec": {"kind": "damping_floor"}}  # no alert setpoint
    assert api.post("/api/v1/rules", role="engineer", json=bad).status_code == 422
    ghost = {**DAMPING_RULE, "machine_id": 4242}
    assert api.post("/api/v1/rules", role="engineer", json=ghost).status_code == 422
    assert api.call("DELETE", f"/api/v1/rules/{rid}", role="engineer").status_code == 204
    assert api.get(f"/api/v1/rules/{rid}").status_code == 404
    assert api.call("DELETE", f"/api/v1/rules/{rid}", role="engineer").status_code == 404


def test_reference_classes(api):
    feed(api.sessions, 0, 0.05)
    mid = api.get("/api/v1/machines").json()["items"][0]["id"]
    healthy = {"name": "healthy", "features": ["f_hz", "zeta"], "mean": [30.0, 0.05],
               "cov": [[0.25, 0.0], [0.0, 1e-4]], "n": 50, "source": "test"}
    body = {"machine_id": None, "classes": [healthy]}
    assert api.call("PUT", "/api/v1/classes", role="operator", json=body).status_code == 403
    assert api.call("PUT", "/api/v1/classes", role="engineer", json=body).status_code == 200
    rub = {**healthy, "name": "rub", "mean": [33.0, 0.02]}
    api.call("PUT", "/api/v1/classes", role="engineer", json={"machine_id": mid, "classes": [rub]})
    assert [c["name"] for c in api.get("/api/v1/classes").json()] == ["healthy"]
    assert sorted(c["name"] for c in api.get("/api/v1/classes", params={"machine_id": mid}).json()) == ["healthy", "rub"]
    asym = {**healthy, "cov": [[1.0, 0.5], [0.0, 1.0]]}
    assert api.call("PUT", "/api/v1/classes", role="engineer", json={"classes": [asym]}).status_code == 422
    assert api.call("DELETE", "/api/v1/classes/rub", role="engineer", params={"machine_id": mid}).status_code == 204
    assert api.call("DELETE", "/api/v1/classes/rub", role="engineer", params={"machine_id": mid}).status_code == 404


def test_timed_shelving_ends_by_itself(db_url, sessions):
    import time

    from fastapi.testclient import TestClient

    from service.api.app import create_app
    from service.api.settings import Settings
    from tests.api.conftest import Api, _tokens

    tokens = _tokens(sessions)
    app = create_app(Settings(db_url=db_url, presence=False, shelve_check_s=0.1))
    with TestClient(app) as c:
        api = Api(c, tokens, sessions, db_url)
        alarm_id = _rule_and_alarm(api)
        r = api.post(f"/api/v1/alarms/{alarm_id}/shelve", role="operator", json={"duration_s": 0.3})
        assert r.json()["alarm"]["state"] == "shelved"
        deadline = time.monotonic() + 10  # hang guard only
        while api.get(f"/api/v1/alarms/{alarm_id}").json()["state"] == "shelved":
            assert time.monotonic() < deadline, "shelving never expired"
            time.sleep(0.05)
        assert api.get(f"/api/v1/alarms/{alarm_id}").json()["state"] == "unack"  # condition still holds
        events = [e["event"] for e in api.get("/api/v1/alarms/events").json()["items"]]
        assert events[-2:] == ["shelve", "shelve_expired"]


def test_shelving_expiry_ends_quietly_when_the_thread_pool_is_gone(db_url, caplog):
    """A server whose loop outlives its interpreter's thread pool (a server thread left running at
    exit): the expiry loop stops with one info line instead of a traceback every period."""
    import asyncio
    import logging
    from concurrent.futures import ThreadPoolExecutor

    from service.api.app import _expire_shelves_forever, create_app
    from service.api.settings import Settings

    app = create_app(Settings(db_url=db_url, presence=False, shelve_check_s=0.01))

    async def main():
        pool = ThreadPoolExecutor(1)
        asyncio.get_running_loop().set_default_executor(pool)
        pool.shutdown()  # as the interpreter does at exit
        await asyncio.wait_for(_expire_shelves_forever(app), timeout=5)  # returns, or TimeoutError fails the test

    with caplog.at_level(logging.INFO, logger="polewatch.api"):
        asyncio.run(main())
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR]
    assert any("shelving expiry stopped" in r.getMessage() for r in caplog.records)
    app.state.db.dispose()
