"""A real uvicorn server in a thread, and a small SSE reader, for the stream tests."""
from __future__ import annotations

import json
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass

import httpx
import uvicorn

from schemas.bus import free_tcp_port
from service.api.app import create_app, stop_streams
from service.api.settings import Settings


@contextmanager
def serve(settings: Settings):
    app = create_app(settings)
    port = free_tcp_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning",
                                           timeout_graceful_shutdown=2))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 20
    while not server.started:
        if time.monotonic() > deadline or not thread.is_alive():
            raise RuntimeError("uvicorn did not start")
        time.sleep(0.02)
    try:
        yield f"http://127.0.0.1:{port}", app
    finally:
        stop_streams(app)
        server.should_exit = True
        thread.join(15)


@dataclass
class Sse:
    id: str | None
    event: str | None
    data: str | None
    comment: str | None

    def json(self):
        return json.loads(self.data)


def sse_messages(response: httpx.Response):
    """Yield SSE messages (comments included, one per comment line) from a streaming response."""
    fields: dict[str, str] = {}
    for line in response.iter_lines():
        if line.startswith(":"):
            yield Sse(None, None, None, line[1:].strip())
        elif line == "":
            if fields:
                yield Sse(fields.get("id"), fields.get("event"), fields.get("data"), None)
                fields = {}
        else:
            k, _, v = line.partition(":")
            fields[k] = v[1:] if v.startswith(" ") else v
