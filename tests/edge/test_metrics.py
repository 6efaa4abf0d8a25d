"""Edge buffer metrics: what /metrics says equals what the buffer holds, read by a real HTTP scrape."""
from __future__ import annotations

import httpx
from prometheus_client.parser import text_string_to_metric_families

from edge.buffer import Buffer
from edge.metrics import EdgeCollector, serve_metrics
from edge.publisher import PublisherStats
from schemas.bus import free_tcp_port

LABELS = {"site": "s1", "machine": "m1", "point": "p1"}


def _scrape(port: int) -> dict[str, float]:
    text = httpx.get(f"http://127.0.0.1:{port}/metrics", timeout=10).text
    return {s.name: s.value for fam in text_string_to_metric_families(text) for s in fam.samples
            if s.labels == LABELS}


def test_buffer_and_publisher_counts_are_served_on_loopback(tmp_path):
    buf = Buffer(tmp_path / "b.sqlite", max_bytes=1 << 20)
    stats = PublisherStats(published=5, replayed=2, acked=3, acks_received=3)
    for seq in range(5):
        buf.put("p1", seq, seq * 1_000_000_000, bytes(100 + seq))
    buf.ack("p1", [0, 1, 2])
    server, _ = serve_metrics(free_tcp_port(), EdgeCollector(buf, lambda: stats, LABELS))
    try:
        port = server.server_address[1]
        assert server.server_address[0] == "127.0.0.1"
        m = _scrape(port)
        assert m["polewatch_edge_buffer_windows"] == buf.frames == 2
        assert m["polewatch_edge_buffer_bytes"] == buf.nbytes == 103 + 104
        assert m["polewatch_edge_buffer_max_bytes"] == 1 << 20
        assert m["polewatch_edge_buffer_evicted_total"] == 0
        assert m["polewatch_edge_windows_published_total"] == 5 and m["polewatch_edge_windows_replayed_total"] == 2
        assert "polewatch_edge_last_ack_timestamp_seconds" not in m
        buf.ack("p1", [3])
        stats.last_ack = 1_700_000_000.5
        m = _scrape(port)  # read at scrape time, not cached
        assert m["polewatch_edge_buffer_windows"] == 1
        assert m["polewatch_edge_last_ack_timestamp_seconds"] == 1_700_000_000.5
    finally:
        server.shutdown()
        buf.close()


def test_before_the_publisher_exists_only_the_buffer_is_reported(tmp_path):
    buf = Buffer(tmp_path / "b.sqlite")
    server, _ = serve_metrics(free_tcp_port(), EdgeCollector(buf, lambda: None, LABELS))
    try:
        m = _scrape(server.server_address[1])
        assert m["polewatch_edge_buffer_windows"] == 0
        assert not any(k.startswith("polewatch_edge_windows") for k in m)
    finally:
        server.shutdown()
        buf.close()
