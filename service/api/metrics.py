"""Prometheus text exposition (format 0.0.4) of request counts, latencies and live gauges.

Hand-written because the API needs three metric families, not a client library.
"""
from __future__ import annotations

import threading
import time
from collections import defaultdict
from collections.abc import Callable

from starlette.types import ASGIApp, Message, Receive, Scope, Send

# Latency bucket upper bounds [s].
BUCKETS = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)


def _labels(**kv: str) -> str:
    def esc(v: str) -> str:
        return v.replace("\\", "\\\\").replace("\n", "\\n").replace('"', '\\"')

    return "{" + ",".join(f'{k}="{esc(str(v))}"' for k, v in kv.items()) + "}"


class Metrics:
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.requests: dict[tuple[str, str, str], int] = defaultdict(int)
        self.hist: dict[tuple[str, str], list[float]] = {}
        self.gauges: dict[str, tuple[str, Callable[[], float]]] = {}
        self.counters: dict[str, int] = defaultdict(int)
        self.counter_help: dict[str, str] = {}

    def observe(self, method: str, route: str, status: int, seconds: float) -> None:
        with self._lock:
            self.requests[(method, route, str(status))] += 1
            h = self.hist.setdefault((method, route), [0.0] * (len(BUCKETS) + 2))
            for i, ub in enumerate(BUCKETS):
                if seconds <= ub:
                    h[i] += 1
            h[-2] += 1  # count (+Inf)
            h[-1] += seconds  # sum

    def gauge(self, name: str, help_: str, fn: Callable[[], float]) -> None:
        self.gauges[name] = (help_, fn)

    def inc(self, name: str, help_: str, by: int = 1) -> None:
        with self._lock:
            self.counter_help[name] = help_
            self.counters[name] += by

    def render(self) -> str:
        out: list[str] = []
        with self._lock:
            out += ["# HELP polewatch_http_requests_total HTTP requests by method, route and status.",
                    "# TYPE polewatch_http_requests_total counter"]
            for (m, r, s), n in sorted(self.requests.items()):
                out.append(f"polewatch_http_requests_total{_labels(method=m, route=r, status=s)} {n}")
            out += ["# HELP polewatch_http_request_duration_seconds Request latency.",
                    "# TYPE polewatch_http_request_duration_seconds histogram"]
            for (m, r), h in sorted(self.hist.items()):
                for ub, c in zip(BUCKETS, h):
                    le = _labels(method=m, route=r, le=repr(ub))
                    out.append(f"polewatch_http_request_duration_seconds_bucket{le} {int(c)}")
                out.append(f"polewatch_http_request_duration_seconds_bucket{_labels(method=m, route=r, le='+Inf')} {int(h[-2])}")
                out.append(f"polewatch_http_request_duration_seconds_count{_labels(method=m, route=r)} {int(h[-2])}")
                out.append(f"polewatch_http_request_duration_seconds_sum{_labels(method=m, route=r)} {h[-1]:.6f}")
            for name, n in sorted(self.counters.items()):
                out += [f"# HELP {name} {self.counter_help[name]}", f"# TYPE {name} counter", f"{name} {n}"]
        for name, (help_, fn) in sorted(self.gauges.items()):
            out += [f"# HELP {name} {help_}", f"# TYPE {name} gauge", f"{name} {float(fn())}"]
        return "\n".join(out) + "\n"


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
