"""Fault tests of the multi-process deployment on PostgreSQL (loopback only, bounded in time).

One run: a startup replay through a Zenoh router to a worker and the API, all separate processes.
During it: kill -9 the worker, the router and the API (each restarted), and restart PostgreSQL.
Afterwards every window seq is stored exactly once, the API answered 503 while the database was
down and recovered by itself, and an SSE client that resumed with Last-Event-ID across the API kill
received every alarm event exactly once.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import threading
import time
from pathlib import Path

import httpx
import pytest
from sqlalchemy import text
from sqlalchemy.engine import make_url

from edge.sources.replay import write_table
from schemas.alarms import AlarmRuleIn, Ellipse, RuleKind, RuleSpec
from schemas.bus import free_tcp_port
from service.alarms import create_rule
from service.api.auth import create_token
from service.physics.jeffcott import Jeffcott, JeffcottStream, cycle_speed
from service.store.db import make_engine, session_factory
from service.store.repository import ensure_point
from tests.edge.procs import Proc, wait_for_log
from tests.helpers.wait import wait_until as _wait

pytestmark = [pytest.mark.postgres, pytest.mark.timeout(400)]
FS = 512.0


def _pg_control() -> list[str] | None:
    """Command prefix that stops/starts the local PostgreSQL cluster, where this test may do it."""
    if os.geteuid() != 0 or shutil.which("pg_ctlcluster") is None or not Path("/etc/postgresql").exists():
        return None
    version = sorted(os.listdir("/etc/postgresql"))[-1]
    return ["pg_ctlcluster", "--skip-systemctl-redirect", version, "main"]


def _startup_file(path: Path, seconds: float) -> Path:
    stream = JeffcottStream(Jeffcott(f_n=44.0), FS, speed=lambda t: cycle_speed(t, rpm_max=4000, ramp=seconds), seed=5)
    c = stream.next(int(seconds * FS))
    return write_table(path, {"x": c["x"], "y": c["y"], "key": c["key"]}, FS)


class SseClient(threading.Thread):
    """Follows the alarm stream, reconnecting with Last-Event-ID like a browser EventSource."""

    def __init__(self, url: str, token: str):
        super().__init__(daemon=True)
        self.url, self.token = url, token
        self.ids: list[int] = []
        self.reconnects = 0
        self.stop = threading.Event()
        self.connected = threading.Event()  # set once the stream answered 200

    def run(self) -> None:
        while not self.stop.is_set():
            headers = {"Authorization": f"Bearer {self.token}", "Last-Event-ID": str(self.ids[-1] if self.ids else 0)}
            try:
                with httpx.stream("GET", self.url, headers=headers, timeout=httpx.Timeout(5.0, read=3.0)) as r:
                    if r.status_code != 200:
                        raise httpx.HTTPError(f"status {r.status_code}")
                    self.connected.set()
                    event_id = None
                    for line in r.iter_lines():
                        if line.startswith("id:"):
                            event_id = int(line[3:].strip())
                        elif line.startswith("data:") and event_id is not None:
                            self.ids.append(event_id)
                            event_id = None
                        if self.stop.is_set():
                            return
            except (httpx.HTTPError, httpx.StreamError, OSError):
                pass
            self.reconnects += 1
            self.stop.wait(0.3)


def test_kill_everything_once_and_restart_postgres(tmp_path, migrated_pg_database):
    pg = _pg_control()
    url = make_url(migrated_pg_database)
    if pg is None or url.host not in ("127.0.0.1", "localhost"):
        pytest.skip("needs root and the local PostgreSQL cluster (pg_ctlcluster) to restart it")
    db_url = migrated_pg_database
    engine = make_engine(db_url)
    sf = session_factory(engine)
    with sf() as s:
        _, machine_id, _ = ensure_point(s, "site-a", "m1", "p1")
        create_rule(s, AlarmRuleIn(name="healthy region", machine_id=machine_id, spec=RuleSpec(
            kind=RuleKind.region, region=Ellipse(center=(44.0, 0.05), axes=(0.6, 0.02)), sense="leave")))
        token = create_token(s, "viewer", "fault-test")
        s.commit()

    record = _startup_file(tmp_path / "startup.npz", seconds=60.0)
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    api_port = free_tcp_port()
    api_url = f"http://127.0.0.1:{api_port}"
    router = Proc("router", ["router", "--listen", ep], tmp_path)
    worker = Proc("worker", ["worker", "--mode", "client", "--connect", ep, "--db", db_url, "--keys", "pw/site-a/**",
                             "--register", "auto"], tmp_path)
    api = Proc("api", ["serve", "--db", db_url, "--port", str(api_port), "--mode", "client", "--connect", ep,
                       "--log-level", "warning"], tmp_path)
    edge = Proc("edge", ["edge", "--source", "replay", "--file", str(record), "--site", "site-a", "--machine", "m1",
                         "--point", "p1", "--connect", ep, "--rate", "2", "--buffer", str(tmp_path / "edge.sqlite"),
                         "--ack-timeout", "2", "--drain-timeout", "90"], tmp_path)
    procs = [edge, worker, api, router]
    sse = SseClient(f"{api_url}/api/v1/stream/alarms", token)
    auth = {"Authorization": f"Bearer {token}"}

    def stored() -> list[int]:
        with engine.connect() as c:
            return [r[0] for r in c.execute(text(
                "SELECT w.seq FROM windows w JOIN points p ON p.id = w.point_id WHERE p.name = 'p1' ORDER BY w.seq"))]

    def api_status() -> tuple[int, str]:
        try:
            r = httpx.get(f"{api_url}/api/v1/machines", headers=auth, timeout=3.0)
            return r.status_code, r.text
        except httpx.HTTPError as exc:
            return 0, str(exc)

    try:
        router.start()
        assert wait_for_log(router, "listening", 30), router.logs()
        worker.start()
        assert wait_for_log(worker, "worker serving", 90), worker.logs()
        api.start()
        assert _wait(lambda: api_status()[0] == 200, 60), api.logs()
        sse.start()
        assert sse.connected.wait(60), "the SSE client never connected"
        edge.start()
        assert _wait(lambda: len(stored()) >= 5, 60), edge.logs() + worker.logs()

        for victim, outage in ((worker, 4.0), (router, 4.0)):
            victim.kill()
            time.sleep(outage)  # the scenario: an outage of this length (not a synchronisation)
            victim.start()
            n = len(stored())
            assert _wait(lambda n=n: len(stored()) > n, 60), victim.logs() + edge.logs()

        api.kill()
        time.sleep(2.0)  # the scenario: the API is down for 2 s
        api.start()
        assert _wait(lambda: api_status()[0] == 200, 60), api.logs()

        subprocess.run([*pg, "stop", "-m", "fast"], check=True, capture_output=True, timeout=60)
        try:
            assert _wait(lambda: api_status()[0] == 503, 15), api_status()
            code, body = api_status()
            assert "database" in body.lower(), body
        finally:
            subprocess.run([*pg, "start"], check=True, capture_output=True, timeout=60)
        assert _wait(lambda: api_status()[0] == 200, 30), api_status()

        assert edge.wait(240) == 0, edge.logs() + worker.logs()
        seqs = stored()
        assert seqs == list(range(len(seqs))), f"missing {sorted(set(range(seqs[-1] + 1)) - set(seqs))}"
        assert len(seqs) == int(60.0 * FS) // 512
        with engine.connect() as c:
            event_ids = [r[0] for r in c.execute(text("SELECT id FROM alarm_events ORDER BY id"))]
        assert event_ids, "the run raised no alarm events to follow"
        assert _wait(lambda: sse.ids[-1:] == event_ids[-1:], 20), (sse.ids, event_ids)
        assert sse.ids == event_ids, "every alarm event exactly once, in order, across the API kill"
        assert sse.reconnects >= 1
    finally:
        sse.stop.set()
        for p in procs:
            p.kill()
        engine.dispose()
