"""Agent presence from Zenoh liveliness tokens, through GET /api/v1/agents and the machine state."""
from __future__ import annotations

import time

from fastapi.testclient import TestClient

from schemas import keys
from schemas.bus import free_tcp_port, open_session
from service.api.app import create_app
from service.api.settings import Settings
from tests.api.conftest import _tokens, feed


def _wait(predicate, timeout: float = 10.0):
    """Poll until predicate() is truthy; the deadline is a hang guard, not a timing requirement."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError("condition not met before the deadline")


def test_agent_appears_and_disappears(db_url, sessions):
    tokens = _tokens(sessions)
    feed(sessions, 0, 0.05)  # the store knows plant/pump1
    port = free_tcp_port()
    app = create_app(Settings(db_url=db_url, zenoh_listen=[f"tcp/127.0.0.1:{port}"]))
    h = {"Authorization": f"Bearer {tokens['viewer']}"}
    with TestClient(app) as c:
        assert c.get("/healthz").json()["zenoh"] == "ok"
        body = c.get("/api/v1/agents", headers=h).json()
        assert body == {"zenoh": "ok", "items": []}
        agent = open_session("peer", connect=[f"tcp/127.0.0.1:{port}"])
        try:
            held = [agent.liveliness().declare_token(keys.alive_key("plant", m)) for m in ("pump1", "unknown-machine")]

            def present():
                items = c.get("/api/v1/agents", headers=h).json()["items"]
                return len([a for a in items if a["present"]]) == 2 and items

            items = _wait(present)
            by_name = {a["machine"]: a for a in items}
            assert by_name["pump1"]["machine_id"] is not None and by_name["unknown-machine"]["machine_id"] is None
            mid = by_name["pump1"]["machine_id"]
            assert c.get(f"/api/v1/machines/{mid}/state", headers=h).json()["present"] is True
            assert "polewatch_agents_present 2.0" in c.get("/metrics", headers=h).text
            assert len(held) == 2  # tokens live as long as their objects
        finally:
            agent.close()  # like a killed agent: its session and tokens vanish

        def gone():
            items = c.get("/api/v1/agents", headers=h).json()["items"]
            return all(not a["present"] for a in items) and items

        items = _wait(gone)
        assert {a["machine"] for a in items} == {"pump1", "unknown-machine"}
        assert c.get(f"/api/v1/machines/{mid}/state", headers=h).json()["present"] is False
