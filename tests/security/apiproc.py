"""A real `polewatch serve` process on loopback with its log in a file, for the API attack replays."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import httpx

from schemas.bus import free_tcp_port
from tests.helpers.wait import wait_until

ROOT = Path(__file__).resolve().parents[2]


@dataclass
class Api:
    base: str
    db_url: str
    log: Path
    tokens: dict[str, str]
    proc: subprocess.Popen

    def h(self, role: str = "viewer") -> dict[str, str]:
        return {"Authorization": f"Bearer {self.tokens[role]}"}

    def ticket(self, role: str = "viewer") -> str:
        r = httpx.post(f"{self.base}/api/v1/stream/tickets", headers=self.h(role), timeout=10)
        assert r.status_code == 201, r.text
        return r.json()["ticket"]

    def log_text(self) -> str:
        return self.log.read_text(errors="replace")


def start_api(tmp: Path, *extra: str) -> Api:
    from service.api.auth import create_token
    from service.store.db import init_db, make_engine, session_factory

    db_url = f"sqlite:///{tmp / 'api.db'}"
    engine = make_engine(db_url)
    init_db(engine)
    with session_factory(engine)() as s:
        tokens = {role: create_token(s, role, f"{role}-user") for role in ("viewer", "operator", "engineer", "admin")}
    engine.dispose()
    port = free_tcp_port()
    log = tmp / "api.log"
    env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=str(ROOT))
    with open(log, "wb") as out:
        proc = subprocess.Popen([sys.executable, "-m", "polewatch.cli", "serve", "--db", db_url, "--port", str(port),
                                 "--no-zenoh", *extra], cwd=tmp, stdout=out, stderr=subprocess.STDOUT, env=env)
    api = Api(f"http://127.0.0.1:{port}", db_url, log, tokens, proc)

    def up() -> bool:
        try:
            return httpx.get(f"{api.base}/healthz", timeout=2).status_code == 200
        except httpx.HTTPError:
            return proc.poll() is not None

    if not wait_until(up, 60) or proc.poll() is not None:
        stop_api(api)
        raise RuntimeError(f"polewatch serve did not start:\n{log.read_text()[-3000:]}")
    return api


def stop_api(api: Api) -> None:
    if api.proc.poll() is None:
        api.proc.send_signal(signal.SIGTERM)
        try:
            api.proc.wait(20)
        except subprocess.TimeoutExpired:
            api.proc.kill()
            api.proc.wait(10)


def sse_lines(response: httpx.Response):
    """(field, value) pairs of an SSE response, one per non-empty line."""
    for line in response.iter_lines():
        if line:
            field, _, value = line.partition(":")
            yield field, value.strip()


def json_or_text(r: httpx.Response):
    try:
        return r.json()
    except json.JSONDecodeError:
        return r.text
