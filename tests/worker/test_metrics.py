"""The worker's stats served as Prometheus metrics (a real HTTP scrape on loopback)."""
from __future__ import annotations

import urllib.request

from prometheus_client.parser import text_string_to_metric_families

from service.worker import WorkerStats
from service.worker.metrics import serve_metrics


def test_metrics_endpoint_serves_the_current_stats():
    stats = WorkerStats(received=40, malformed=1, stored=30, duplicates=2, poles=57, alarms=3, failed=4, batches=8)
    server = serve_metrics(stats, 0)
    try:
        assert server.httpd.server_address[0] == "127.0.0.1"
        url = f"http://127.0.0.1:{server.port}/metrics"
        stats.stored += 5   # read when scraped, not when served
        text = urllib.request.urlopen(url, timeout=10).read().decode()
    finally:
        server.shutdown()
    got = {s.name: s.value for fam in text_string_to_metric_families(text) for s in fam.samples}
    expected = {f"polewatch_worker_{k}_total": float(v) for k, v in stats.as_dict().items() if k != "last_error"}
    assert {k: got[k] for k in expected} == expected
    assert got["polewatch_worker_mean_batch_frames"] == 40 / 8
