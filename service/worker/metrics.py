"""The worker's :class:`~service.worker.stats.WorkerStats` as Prometheus metrics (prometheus_client).

A collector reads the counters when scraped (nothing is counted twice, the worker's hot path is
untouched). Metric names: ``polewatch_worker_<counter>_total`` for the counters of WorkerStats
(received, malformed, stored, duplicates, poles, alarms, failed, batches), and
``polewatch_worker_mean_batch_frames`` (received / batches). :func:`serve_metrics` serves them on
``127.0.0.1:PORT/metrics`` in a thread of its own (``polewatch worker --metrics-port``; off by
default); bound to loopback only: put a reverse proxy or the Prometheus agent on the same host.
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import fields

from prometheus_client import CollectorRegistry, start_http_server
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily
from prometheus_client.registry import Collector

from service.worker.stats import WorkerStats

__all__ = ["WorkerCollector", "worker_registry", "serve_metrics", "MetricsServer"]

_HELP = {
    "received": "window frames taken from the bus",
    "malformed": "frames dropped as undecodable",
    "stored": "new windows stored",
    "duplicates": "windows already stored (acknowledged again)",
    "poles": "poles stored",
    "alarms": "alarm events emitted",
    "failed": "windows whose transaction failed (left unacknowledged for replay)",
    "batches": "batches processed",
}


class WorkerCollector(Collector):
    def __init__(self, stats: WorkerStats, prefix: str = "polewatch_worker") -> None:
        self.stats, self.prefix = stats, prefix
        names = {f.name for f in fields(WorkerStats)} - {"last_error"}
        if names != set(_HELP):   # a counter added to WorkerStats must be exported (and described)
            raise RuntimeError(f"WorkerStats counters {sorted(names)} differ from the exported {sorted(_HELP)}")

    def collect(self) -> Iterator[CounterMetricFamily | GaugeMetricFamily]:
        s = self.stats
        for name, text in _HELP.items():
            c = CounterMetricFamily(f"{self.prefix}_{name}", text)
            c.add_metric([], float(getattr(s, name)))
            yield c
        g = GaugeMetricFamily(f"{self.prefix}_mean_batch_frames", "mean frames per batch (received / batches)")
        g.add_metric([], s.received / s.batches if s.batches else 0.0)
        yield g


def worker_registry(stats: WorkerStats) -> CollectorRegistry:
    """A registry of its own holding the worker's collector (not the process-global one)."""
    reg = CollectorRegistry(auto_describe=True)
    reg.register(WorkerCollector(stats))
    return reg


class MetricsServer:
    def __init__(self, stats: WorkerStats, port: int, addr: str) -> None:
        self.httpd, self.thread = start_http_server(port, addr=addr, registry=worker_registry(stats))
        self.port = self.httpd.server_address[1]

    def shutdown(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        self.thread.join(5.0)


def serve_metrics(stats: WorkerStats, port: int, addr: str = "127.0.0.1") -> MetricsServer:
    """Serve ``stats`` at ``http://addr:port/metrics`` (port 0: any free port, see ``.port``)."""
    return MetricsServer(stats, port, addr)
