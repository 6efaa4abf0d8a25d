"""Node-RED 4.1.x as a real SCADA client: polls the REST state and receives alarms over the WebSocket."""
from __future__ import annotations

import json
import subprocess
import threading

import pytest
import uvicorn

from schemas.alarms import AlarmRuleIn, RuleKind, RuleSpec
from schemas.bus import free_tcp_port
from service.alarms import create_rule
from service.api.app import create_app
from service.api.auth import create_token
from service.api.settings import Settings
from service.store.db import init_db, make_engine, session_factory
from service.store.repository import find_machine
from tests.helpers.wait import wait_until as _wait
from tests.scada.nodered import node_red_bin, scada_flow
from tests.scada.seeding import store_window


def _lines(path):
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


@pytest.mark.timeout(900)
def test_node_red_polls_state_and_receives_alarms(tmp_path):
    launcher = node_red_bin()
    if isinstance(launcher, str):
        pytest.skip(launcher)
    db_url = f"sqlite:///{tmp_path / 'pw.db'}"
    engine = make_engine(db_url)
    init_db(engine)
    sf = session_factory(engine)
    store_window(sf, 's1', 'fan', 0, zeta=0.05)
    with sf() as s:
        create_rule(s, AlarmRuleIn(name="damping floor", machine_id=find_machine(s, "s1", "fan"),
                                   spec=RuleSpec(kind=RuleKind.damping_floor, alert=0.02)))
        token = create_token(s, "viewer", "node-red")
        s.commit()

    port = free_tcp_port()
    server = uvicorn.Server(uvicorn.Config(create_app(Settings(db_url=db_url, presence=False, stream_poll_s=0.2)),
                                           host="127.0.0.1", port=port, log_level="warning"))
    threading.Thread(target=server.run, daemon=True).start()
    assert _wait(lambda: server.started, 20)

    out = tmp_path / "scada.jsonl"
    flows = tmp_path / "flows.json"
    flows.write_text(json.dumps(scada_flow(f"http://127.0.0.1:{port}", token, out)))
    nr_port = free_tcp_port()
    settings = tmp_path / "settings.js"
    settings.write_text(f"module.exports = {{ uiHost: '127.0.0.1', uiPort: {nr_port}, flowFile: '{flows}', "
                        f"userDir: '{tmp_path / 'nr'}', httpAdminRoot: false, logging: {{console: {{level: 'warn'}}}} }};\n")
    proc = subprocess.Popen([str(launcher), "--settings", str(settings)], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        assert _wait(lambda: any(msg["kind"] == "state" for msg in _lines(out)), 90), "Node-RED never polled the state"
        state = next(msg for msg in _lines(out) if msg["kind"] == "state")
        assert state["status"] == 200
        assert state["body"]["items"][0]["machine"] == "fan"
        assert state["body"]["items"][0]["status"] == "ok"
        store_window(sf, 's1', 'fan', 1, zeta=0.005)

        def events():
            return [msg["body"]["event"] for msg in _lines(out) if msg["kind"] == "alarm" and msg["body"]["type"] == "alarm"]

        assert _wait(lambda: any(e.get("rule_name") == "damping floor" and e.get("to_state") == "unack"
                                 for e in events()), 120), \
            f"the damping-floor alarm never reached Node-RED: {events()}"
        assert _wait(lambda: any(msg["kind"] == "state" and msg["body"]["items"][0]["status"] == "alert"
                                 for msg in _lines(out)), 60)
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
        server.should_exit = True
        engine.dispose()
