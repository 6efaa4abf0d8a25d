"""Prometheus metrics of one edge agent: the store-and-forward buffer and the publisher's counters.

Read at scrape time from the objects that keep them (nothing is counted twice), on a registry of
its own, served by ``polewatch edge --metrics-port PORT`` on 127.0.0.1 only (off by default).
"""
from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

from prometheus_client import CollectorRegistry, start_http_server
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily
from prometheus_client.registry import Collector

__all__ = ["EdgeCollector", "serve_metrics"]

# publisher stats attribute -> (metric name without _total, help)
_COUNTERS = {
    "published": ("polewatch_edge_windows_published", "Windows put live."),
    "replayed": ("polewatch_edge_windows_replayed", "Windows put again from the buffer."),
    "acked": ("polewatch_edge_windows_acked", "Windows acknowledged by a worker (and forgotten)."),
    "acks_received": ("polewatch_edge_acks_received", "Ack messages received."),
    "bad_acks": ("polewatch_edge_bad_acks", "Ack messages refused."),
    "put_errors": ("polewatch_edge_put_errors", "Zenoh put calls that failed."),
}


class EdgeCollector(Collector):
    """``buffer``: an :class:`edge.buffer.Buffer`; ``stats``: returns the publisher's stats object
    (a callable, because the agent builds its publisher after the buffer)."""

    def __init__(self, buffer: Any, stats: Callable[[], Any | None], labels: dict[str, str]) -> None:
        self.buffer = buffer
        self.stats = stats
        self.labels = labels

    def _gauge(self, name: str, help_: str, value: float) -> GaugeMetricFamily:
        g = GaugeMetricFamily(name, help_, labels=list(self.labels))
        g.add_metric(list(self.labels.values()), float(value))
        return g

    def _counter(self, name: str, help_: str, value: float) -> CounterMetricFamily:
        c = CounterMetricFamily(name, help_, labels=list(self.labels))
        c.add_metric(list(self.labels.values()), float(value))
        return c

    def collect(self) -> Iterator[GaugeMetricFamily | CounterMetricFamily]:
        b = self.buffer
        yield self._gauge("polewatch_edge_buffer_windows", "Windows held in the buffer (not acknowledged yet).", b.frames)
        yield self._gauge("polewatch_edge_buffer_bytes", "Bytes held in the buffer.", b.nbytes)
        yield self._gauge("polewatch_edge_buffer_max_bytes", "Buffer bound; full means the oldest are evicted.", b.max_bytes)
        yield self._counter("polewatch_edge_buffer_evicted", "Windows evicted because the buffer was full.", b.evicted)
        stats = self.stats()
        if stats is None:
            return
        for attr, (name, help_) in _COUNTERS.items():
            yield self._counter(name, help_, getattr(stats, attr))
        yield self._counter("polewatch_edge_gaps", "Gaps in the published sequence (evictions) reported.", len(stats.gaps))
        if stats.last_ack is not None:
            yield self._gauge("polewatch_edge_last_ack_timestamp_seconds", "Unix time of the last ack.", stats.last_ack)


def serve_metrics(port: int, collector: Collector, host: str = "127.0.0.1") -> tuple[Any, CollectorRegistry]:
    """Serve ``collector`` over HTTP at ``http://host:port/metrics``; returns (server, registry).
    Stop with ``server.shutdown()``."""
    registry = CollectorRegistry(auto_describe=False)
    registry.register(collector)
    server, _thread = start_http_server(port, addr=host, registry=registry)
    return server, registry
