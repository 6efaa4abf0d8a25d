"""The secured bus with real processes: `polewatch router`, `worker`, `edge` with `--zenoh-config`
files from `polewatch certs`, TLS endpoints. The edge's windows are all stored and acknowledged; an
edge process started with one machine's credentials but another machine's name stores nothing."""
from __future__ import annotations

import sqlite3
import subprocess
import sys
import time

import pytest

from edge.sources.replay import write_table
from schemas.bus import free_tcp_port
from tests.edge.conftest import startup_arrays
from tests.edge.procs import ROOT, Proc, wait_for_log


def _stored(db) -> dict[str, int]:
    if not db.exists():
        return {}
    with sqlite3.connect(db) as c:
        return dict(c.execute("SELECT m.name, COUNT(*) FROM windows w JOIN points p ON p.id = w.point_id "
                              "JOIN machines m ON m.id = p.machine_id GROUP BY m.name"))


def _left(buffer) -> int:
    with sqlite3.connect(buffer) as c:
        return c.execute("SELECT COUNT(*) FROM frames").fetchone()[0]


@pytest.mark.timeout(420)
def test_edge_worker_router_processes_over_tls_and_acl(tmp_path):
    pki = tmp_path / "pki"
    subprocess.run([sys.executable, "-m", "polewatch.cli", "certs", "--out", str(pki), "--edge", "s1/m1",
                    "--worker", "w=pw/s1/**", "--router-host", "localhost"], cwd=ROOT, check=True, timeout=120,
                   capture_output=True)
    z = pki / "zenoh"
    data = startup_arrays(seconds=20.0, fs=512.0, rpm1=3000.0)
    rec = write_table(tmp_path / "startup.npz", {k: data[k] for k in ("x", "y", "key")}, 512.0)
    port = free_tcp_port()
    ep = f"tls/localhost:{port}"
    db = tmp_path / "pw.db"
    router = Proc("router", ["router", "--listen", f"tls/127.0.0.1:{port}", "--zenoh-config", str(z / "router.json5")],
                  tmp_path)
    worker = Proc("worker", ["worker", "--connect", ep, "--keys", "pw/s1/**", "--db", f"sqlite:///{db}",
                             "--zenoh-config", str(z / "worker-w.json5"), "--register", "auto"], tmp_path)

    def edge(name: str, machine: str, drain: float) -> Proc:
        return Proc(name, ["edge", "--source", "replay", "--file", str(rec), "--site", "s1", "--machine", machine,
                           "--connect", ep, "--rate", "0", "--buffer", str(tmp_path / f"{name}.sqlite"),
                           "--ack-timeout", "1", "--drain-timeout", str(drain),
                           "--zenoh-config", str(z / "edge-s1-m1.json5")], tmp_path)

    own, liar = edge("edge-own", "m1", 120), edge("edge-liar", "m2", 8)  # the liar uses m1's credentials
    procs = [own, liar, worker, router]
    try:
        router.start()
        assert wait_for_log(router, "listening", 60), router.logs()
        worker.start()
        assert wait_for_log(worker, "worker serving", 180), worker.logs()
        time.sleep(1.0)
        own.start()
        liar.start()
        assert own.wait(300) == 0, own.logs() + worker.logs()
        liar.wait(120)
        stored = _stored(db)
        n = int(len(data["x"]) // 512)
        assert stored.get("m1") == n, (stored, own.logs())
        assert _left(tmp_path / "edge-own.sqlite") == 0  # every window acknowledged over TLS
        assert "m2" not in stored, stored
        assert _left(tmp_path / "edge-liar.sqlite") == n  # nothing the liar sent was ever acknowledged
    finally:
        for p in procs:
            p.kill()
