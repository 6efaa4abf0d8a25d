"""Prometheus metrics of one API process (prometheus_client, text exposition format 0.0.4): request
counts and latencies by route template, plus live gauges registered by the parts that own them.

Each app has its own registry (several apps live in one test process); ``/metrics`` renders it.
"""
from __future__ import annotations

import time
from collections.abc import Callable

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, disable_created_metrics, generate_latest
from starlette.types import ASGIApp, Message, Receive, Scope, Send

# No *_created series: Prometheus does not need them and they double the exposition.
disable_created_metrics()

# Latency bucket upper bounds [s].
BUCKETS = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)


class Metrics:
    """The metric families of one app: ``observe`` (per request), ``gauge`` (read at scrape time),
    ``inc`` (named counters)."""

    def __init__(self) -> None:
        self.registry = CollectorRegistry(auto_describe=True)
        self.requests = Counter("polewatch_http_requests_total", "HTTP requests by method, route and status.",
                                ["method", "route", "status"], registry=self.registry)
        self.latency = Histogram("polewatch_http_request_duration_seconds", "Request latency.", ["method", "route"],
                                 buckets=BUCKETS, registry=self.registry)
        self.gauges: dict[str, Gauge] = {}
        self.counters: dict[str, Counter] = {}

    def observe(self, method: str, route: str, status: int, seconds: float) -> None:
        self.requests.labels(method, route, str(status)).inc()
        self.latency.labels(method, route).observe(seconds)

    def gauge(self, name: str, help_: str, fn: Callable[[], float]) -> None:
        """A gauge whose value is ``fn()`` at scrape time (registering the name again replaces ``fn``)."""
        g = self.gauges.get(name)
        if g is None:
            g = self.gauges[name] = Gauge(name, help_, registry=self.registry)
        g.set_function(lambda: float(fn()))

    def inc(self, name: str, help_: str, by: int = 1) -> None:
        """Add ``by`` to the counter ``name`` (exposed as ``name`` with the ``_total`` suffix)."""
        c = self.counters.get(name)
        if c is None:
            c = self.counters[name] = Counter(name, help_, registry=self.registry)
        c.inc(by)

    def render(self) -> str:
        return generate_latest(self.registry).decode()


class MetricsMiddleware:
    """Times every HTTP request and labels it by its route template, not its raw path."""

    def __init__(self, app: ASGIApp, metrics: Metrics) -> None:
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        status = {"code": 500}
        t0 = time.perf_counter()

        async def _send(message: Message) -> None:
            if message["type"] == "http.response.start":
                status["code"] = message["status"]
            await send(message)

        try:
            await self.app(scope, receive, _send)
        finally:
            route = scope.get("route")
            path = getattr(route, "path", None) or "unmatched"
            self.metrics.observe(scope["method"], path, status["code"], time.perf_counter() - t0)


class BodyLimitMiddleware:
    """413 for request bodies over ``max_bytes``, whether announced by Content-Length or streamed."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        for k, v in scope.get("headers", []):
            if k == b"content-length":
                try:
                    too_big = int(v) > self.max_bytes
                except ValueError:
                    too_big = False
                if too_big:
                    await self._refuse(send)
                    return
        # Chunked bodies: read up to the limit here (FastAPI would turn an error raised while it
        # reads into a 400), then replay what was read.
        chunks: list[bytes] = []
        seen = 0
        while True:
            message = await receive()
            if message["type"] != "http.request":
                await self.app(scope, _replay([message], receive), send)
                return
            chunks.append(message.get("body", b""))
            seen += len(chunks[-1])
            if seen > self.max_bytes:
                await self._refuse(send)
                return
            if not message.get("more_body", False):
                break
        body = {"type": "http.request", "body": b"".join(chunks), "more_body": False}
        await self.app(scope, _replay([body], receive), send)

    async def _refuse(self, send: Send) -> None:
        body = f'{{"detail":"request body exceeds {self.max_bytes} bytes"}}'.encode()
        await send({"type": "http.response.start", "status": 413,
                    "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]})
        await send({"type": "http.response.body", "body": body})


def _replay(messages: list[Message], receive: Receive) -> Receive:
    pending = list(messages)

    async def _receive() -> Message:
        if pending:
            return pending.pop(0)
        return await receive()

    return _receive
