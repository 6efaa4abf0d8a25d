"""`polewatch worker --metrics-port`: a real worker process behind a real router; the window a
test publishes shows up in the scraped counters (and nothing listens without the option)."""
from __future__ import annotations

import socket
import time
import urllib.request

from prometheus_client.parser import text_string_to_metric_families

from schemas import keys
from schemas.bus import free_tcp_port, open_session
from tests.edge.procs import Proc, wait_for_log
from tests.worker.test_fast_path import ar2, frame


def _scrape(port: int) -> dict[str, float]:
    text = urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=5).read().decode()
    return {s.name: s.value for fam in text_string_to_metric_families(text) for s in fam.samples}


def test_worker_process_serves_its_stats_on_loopback(tmp_path):
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    mport = free_tcp_port()
    router = Proc("router", ["router", "--listen", ep], tmp_path)
    worker = Proc("worker", ["worker", "--connect", ep, "--db", f"sqlite:///{tmp_path / 'pw.db'}",
                             "--metrics-port", str(mport), "--register", "auto"], tmp_path)
    zs = None
    try:
        router.start()
        assert wait_for_log(router, "listening", 60), router.logs()
        worker.start()
        assert wait_for_log(worker, "worker serving", 180), worker.logs()
        assert f"metrics on 127.0.0.1:{mport}" in worker.logs()
        assert _scrape(mport)["polewatch_worker_received_total"] == 0.0
        zs = open_session("client", [], [ep])
        pub = zs.declare_publisher(keys.window_key("s1", "m1", "p1"))
        data = ar2(0.05, 1)
        deadline = time.monotonic() + 120
        got: dict[str, float] = {}
        while time.monotonic() < deadline:
            # resent until the subscription has reached the router: a resend is acknowledged, not stored twice
            pub.put(frame("m1", 0, data))
            got = _scrape(mport)
            if got["polewatch_worker_stored_total"] >= 1:
                break
            time.sleep(0.2)
        assert got["polewatch_worker_stored_total"] == 1.0, worker.logs()
        assert got["polewatch_worker_received_total"] >= 1.0 and got["polewatch_worker_malformed_total"] == 0.0
        # bound to loopback only
        with socket.socket() as s:
            s.settimeout(2)
            host = socket.gethostbyname(socket.gethostname())
            if not host.startswith("127."):
                assert s.connect_ex((host, mport)) != 0
    finally:
        if zs is not None:
            zs.close()
        worker.stop()
        router.stop()
