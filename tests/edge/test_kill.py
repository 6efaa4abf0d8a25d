"""Acceptance: kill the worker (or the router) for 10 s in the middle of a startup replay and restart
it; every seq from first to last must be stored exactly once. Real processes, real Zenoh, real store."""
import sqlite3
import time

import pytest

from edge.sources.replay import write_table
from schemas import keys
from schemas.bus import free_tcp_port, open_session
from tests.edge.conftest import startup_arrays, wait_matched
from tests.edge.procs import Proc, wait_for_log

OUTAGE_S = 10.0


def stored(db) -> list[int]:
    with sqlite3.connect(db) as c:
        return [r[0] for r in c.execute(
            "SELECT w.seq FROM windows w JOIN points p ON p.id = w.point_id WHERE p.name = 'p1' ORDER BY w.seq")]


def issued(buffer) -> int:
    with sqlite3.connect(buffer) as c:
        (n,) = c.execute("SELECT next_seq FROM seqs WHERE point = 'p1'").fetchone()
        (left,) = c.execute("SELECT COUNT(*) FROM frames").fetchone()
    return n, left


@pytest.mark.parametrize("victim", ["worker", "router"])
def test_kill_and_restart_loses_nothing(tmp_path, victim):
    fs = 512.0
    data = startup_arrays(seconds=60.0, fs=fs, rpm1=3000.0)
    rec = write_table(tmp_path / "startup.npz", {k: data[k] for k in ("x", "y", "key")}, fs)
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    db, buffer = tmp_path / "pw.db", tmp_path / "edge.sqlite"
    router = Proc("router", ["router", "--listen", ep], tmp_path)
    worker = Proc("worker", ["worker", "--connect", ep, "--db", f"sqlite:///{db}", "--register", "auto"], tmp_path)
    edge = Proc("edge", ["edge", "--source", "replay", "--file", str(rec), "--site", "s1", "--machine", "m1", "--point", "p1",
                         "--connect", ep, "--rate", "3", "--buffer", str(buffer), "--ack-timeout", "1",
                         "--drain-timeout", "180"], tmp_path)
    procs = [edge, worker, router]
    try:
        router.start()
        assert wait_for_log(router, "listening", 60), router.logs()
        worker.start()
        assert wait_for_log(worker, "worker serving", 180), worker.logs()
        probe = open_session("client", connect=[ep])
        try:  # the worker's window subscription has reached the router
            wait_matched(probe, keys.window_key("s1", "m1", "p1"))
        finally:
            probe.close()
        edge.start()
        # 60 s of data at 3x: ~20 s of replay; the outage covers the middle of the startup
        deadline = time.monotonic() + 180  # generous: the test machine may be heavily shared
        while time.monotonic() < deadline and len(stored(db) if db.exists() else []) < 8:
            time.sleep(0.1)
        assert len(stored(db)) >= 8, edge.logs() + worker.logs()
        victim_proc = worker if victim == "worker" else router
        victim_proc.kill()
        time.sleep(OUTAGE_S)  # the scenario: an outage of this length (not a synchronisation)
        assert edge.alive, edge.logs()
        victim_proc.start()
        rc = edge.wait(300)
        assert rc == 0, edge.logs() + worker.logs()
        n, left = issued(buffer)
        got = stored(db)
        assert left == 0, edge.logs()
        assert n == int(len(data["x"]) // 512)
        assert got == list(range(n)), f"missing {sorted(set(range(n)) - set(got))}\n" + edge.logs() + worker.logs()
        with sqlite3.connect(db) as c:
            replayed = c.execute("SELECT COUNT(*) FROM windows WHERE quality LIKE '%replayed%'").fetchone()[0]
        assert replayed > 0  # the outage really was bridged by the buffer
    finally:
        for p in procs:
            p.kill()
