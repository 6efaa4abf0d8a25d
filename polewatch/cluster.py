"""`make cluster`: PoleWatch as separate processes on one machine, like a plant runs it.

A Zenoh router, two workers sharded by key expression (site-a, site-b), the API on PostgreSQL and
N simulated edge agents (clients of the router), each its own OS process. The supervisor here only
starts, watches and stops them; it carries no data.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

from schemas.bus import DEFAULT_ROUTER

SITES = ("site-a", "site-b")


@dataclass
class ClusterConfig:
    db_url: str = "postgresql+psycopg://postgres@127.0.0.1:5432/polewatch_cluster"
    router: str = DEFAULT_ROUTER
    api_port: int = 8000
    machines: int = 50
    rate: float = 1.0
    var_dir: Path = Path("var/cluster")
    duration: float | None = None


@dataclass
class Proc:
    name: str
    argv: list[str]
    popen: subprocess.Popen | None = None
    log: Path | None = None
    restarts: int = 0


@dataclass
class Cluster:
    cfg: ClusterConfig
    procs: list[Proc] = field(default_factory=list)

    def _cmd(self, *args: str) -> list[str]:
        return [sys.executable, "-m", "polewatch.cli", *args]

    def plan(self) -> list[Proc]:
        c = self.cfg
        procs = [Proc("router", self._cmd("router", "--listen", c.router))]
        for site in SITES:
            procs.append(Proc(f"worker-{site}", self._cmd(
                "worker", "--mode", "client", "--connect", c.router, "--db", c.db_url, "--keys", f"pw/{site}/**",
                "--register", "auto", "--register-rate", "1000", "--register-burst", "5000")))  # sec-bus #18
        procs.append(Proc("api", self._cmd("serve", "--db", c.db_url, "--port", str(c.api_port), "--mode", "client",
                                           "--connect", c.router, "--log-level", "warning")))
        for i in range(c.machines):
            site = SITES[i % len(SITES)]
            machine = f"m{i + 1:03d}"
            procs.append(Proc(f"edge-{site}-{machine}", self._cmd(
                "edge", "--source", "sim", "--site", site, "--machine", machine, "--connect", c.router,
                "--rate", str(c.rate), "--seed", str(i + 1),
                "--buffer", str(c.var_dir / "edge" / f"{site}-{machine}.sqlite"))))
        return procs

    def start(self) -> None:
        self.cfg.var_dir.mkdir(parents=True, exist_ok=True)
        (self.cfg.var_dir / "logs").mkdir(exist_ok=True)
        ensure_database(self.cfg.db_url)
        self.procs = self.plan()
        for p in self.procs:
            self._spawn(p)
            if p.name == "router":
                time.sleep(1.0)  # the others connect to it
            if p.name == "api":
                time.sleep(2.0)  # let it migrate the store before workers write (init_db is idempotent anyway)

    def _spawn(self, p: Proc) -> None:
        p.log = self.cfg.var_dir / "logs" / f"{p.name}.log"
        fh = open(p.log, "ab")
        p.popen = subprocess.Popen(p.argv, stdout=fh, stderr=subprocess.STDOUT, start_new_session=True,
                                   env={**os.environ, "PYTHONUNBUFFERED": "1"})

    def watch(self) -> list[str]:
        """Restart processes that died (as systemd or compose would); names of the restarted."""
        restarted = []
        for p in self.procs:
            if p.popen is not None and p.popen.poll() is not None:
                p.restarts += 1
                restarted.append(f"{p.name} (exit {p.popen.returncode})")
                self._spawn(p)
        return restarted

    def stop(self) -> None:
        # edges first, so they drain their buffers to a still-running worker
        order = [p for p in self.procs if p.name.startswith("edge")] + [p for p in self.procs if not p.name.startswith("edge")]
        for group in (order[: self.cfg.machines], order[self.cfg.machines:]):
            for p in group:
                if p.popen is not None and p.popen.poll() is None:
                    p.popen.send_signal(signal.SIGTERM)
            for p in group:
                if p.popen is not None:
                    try:
                        p.popen.wait(40)
                    except subprocess.TimeoutExpired:
                        p.popen.kill()


def ensure_database(db_url: str) -> None:
    """Create the PostgreSQL database of ``db_url`` if it does not exist (needs CREATEDB)."""
    url = make_url(db_url)
    if not url.drivername.startswith("postgresql"):
        return
    admin = create_engine(url.set(database="postgres"), isolation_level="AUTOCOMMIT")
    try:
        with admin.connect() as conn:
            exists = conn.scalar(text("SELECT 1 FROM pg_database WHERE datname = :n"), {"n": url.database})
            if not exists:
                conn.execute(text(f'CREATE DATABASE "{url.database}"'))
    finally:
        admin.dispose()
