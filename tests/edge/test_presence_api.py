"""The agent appears in GET /api/v1/agents once it runs and disappears once it is killed (router, API
and agent as separate processes). Conditions, not latencies: the shared machine sets the pace, so the
waits are generous and the measured latencies are printed, not asserted (a timing belongs in bench/)."""
import subprocess
import sys
import time

import httpx

from edge.sources.replay import write_table
from schemas.bus import free_tcp_port
from tests.edge.conftest import startup_arrays
from tests.edge.procs import ROOT, Proc, wait_for_log

TIMEOUT_S = 60.0  # a condition that has not happened by then is a failure, not a slow machine


def present(client, token) -> dict:
    r = client.get("/api/v1/agents", headers={"Authorization": f"Bearer {token}"})
    r.raise_for_status()
    return {(a["site"], a["machine"]): a["present"] for a in r.json()["items"]}


def poll(cond, timeout):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if cond():
            return time.monotonic() - t0
        time.sleep(0.02)
    return None


def test_agent_presence_in_the_api(tmp_path):
    db = f"sqlite:///{tmp_path / 'pw.db'}"
    token = subprocess.run([sys.executable, "-m", "polewatch.cli", "token", "create", "--role", "viewer", "--db", db],
                           cwd=ROOT, capture_output=True, text=True, timeout=120, check=True).stdout.strip().splitlines()[-1]
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    port = free_tcp_port()
    data = startup_arrays(seconds=120.0, fs=512.0)
    rec = write_table(tmp_path / "run.npz", {k: data[k] for k in ("x", "y", "key")}, 512.0)
    router = Proc("router", ["router", "--listen", ep], tmp_path)
    api = Proc("api", ["serve", "--db", db, "--port", str(port), "--connect", ep, "--mode", "client"], tmp_path)
    edge = Proc("edge", ["edge", "--source", "replay", "--file", str(rec), "--site", "s1", "--machine", "m1",
                         "--connect", ep, "--rate", "1", "--buffer", str(tmp_path / "b.sqlite")], tmp_path)
    try:
        router.start()
        assert wait_for_log(router, "listening", 60), router.logs()
        api.start()
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=5.0) as client:
            def up():
                try:
                    return client.get("/healthz").status_code < 500
                except httpx.HTTPError:
                    return False
            assert poll(up, 60) is not None, api.logs()
            assert ("s1", "m1") not in present(client, token)
            edge.start()
            assert wait_for_log(edge, "edge s1/m1/p1", 120), edge.logs()
            appeared = poll(lambda: present(client, token).get(("s1", "m1")) is True, TIMEOUT_S)
            assert appeared is not None, edge.logs() + api.logs()
            edge.kill()
            gone = poll(lambda: present(client, token).get(("s1", "m1")) is False, TIMEOUT_S)
            assert gone is not None, api.logs()
            print(f"presence: appeared {appeared:.3f} s after the agent started, gone {gone:.3f} s after SIGKILL")
    finally:
        for p in (edge, api, router):
            p.kill()
