"""Run `polewatch` sub-commands as processes for the kill tests: logs to files, always cleaned up."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


class Proc:
    def __init__(self, name: str, args: list[str], logdir: Path):
        self.name, self.args, self.logdir = name, args, logdir
        self.p: subprocess.Popen | None = None
        self.starts = 0

    def start(self) -> Proc:
        self.starts += 1
        log = open(self.logdir / f"{self.name}-{self.starts}.log", "wb")
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.p = subprocess.Popen([sys.executable, "-m", "polewatch.cli", *self.args], cwd=ROOT, stdout=log,
                                  stderr=subprocess.STDOUT, env=env)
        log.close()
        return self

    def kill(self) -> None:
        """SIGKILL: no goodbye, as in a crash."""
        if self.p is not None and self.p.poll() is None:
            self.p.kill()
            self.p.wait(10)

    def stop(self, timeout: float = 10.0) -> None:
        if self.p is not None and self.p.poll() is None:
            self.p.send_signal(signal.SIGTERM)
            try:
                self.p.wait(timeout)
            except subprocess.TimeoutExpired:
                self.kill()

    def wait(self, timeout: float) -> int | None:
        try:
            return self.p.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    @property
    def alive(self) -> bool:
        return self.p is not None and self.p.poll() is None

    def logs(self) -> str:
        return "\n".join(f"--- {f.name}\n{f.read_text(errors='replace')[-3000:]}"
                         for f in sorted(self.logdir.glob(f"{self.name}-*.log")))


def wait_for_log(proc: Proc, text: str, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    path = proc.logdir / f"{proc.name}-{proc.starts}.log"
    while time.monotonic() < deadline:
        if path.exists() and text in path.read_text(errors="replace"):
            return True
        if not proc.alive:
            return False
        time.sleep(0.05)
    return False
