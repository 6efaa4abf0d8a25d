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


class TcpProxy:
    """Forwards 127.0.0.1:<port> to a target; ``stop()`` cuts every connection (a database "going down"),
    ``start()`` brings it back on the same port."""

    def __init__(self, target_host: str, target_port: int) -> None:
        import socket

        self._socket = socket
        self.target = (target_host, target_port)
        self.port = free_tcp_port()
        self._conns: list = []
        self._listener = None
        self._lock = threading.Lock()

    def start(self) -> TcpProxy:
        s = self._socket.socket()
        s.setsockopt(self._socket.SOL_SOCKET, self._socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", self.port))
        s.listen(16)
        self._listener = s
        threading.Thread(target=self._accept, args=(s,), daemon=True).start()
        return self

    def _accept(self, listener) -> None:
        while True:
            try:
                client, _ = listener.accept()
            except OSError:
                return
            try:
                upstream = self._socket.create_connection(self.target)
            except OSError:
                client.close()
                continue
            with self._lock:
                self._conns += [client, upstream]
            for a, b in ((client, upstream), (upstream, client)):
                threading.Thread(target=self._pipe, args=(a, b), daemon=True).start()

    @staticmethod
    def _pipe(src, dst) -> None:
        try:
            while data := src.recv(65536):
                dst.sendall(data)
        except OSError:
            pass
        finally:
            for s in (src, dst):
                try:
                    s.close()
                except OSError:
                    pass

    def stop(self) -> None:
        if self._listener is not None:
            try:  # wakes the blocked accept(); close() alone leaves the socket listening
                self._listener.shutdown(self._socket.SHUT_RDWR)
            except OSError:
                pass
            self._listener.close()
            self._listener = None
        with self._lock:
            conns, self._conns = self._conns, []
        for c in conns:
            try:
                c.shutdown(self._socket.SHUT_RDWR)
            except OSError:
                pass
            c.close()
