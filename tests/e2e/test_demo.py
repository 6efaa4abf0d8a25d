"""`polewatch demo --duration S` exits 0 with a summary in which published == stored."""
from __future__ import annotations

import json
import subprocess
import sys

from schemas.bus import free_tcp_port


def test_demo_runs_by_itself_and_stores_every_window(tmp_path):
    port = free_tcp_port()
    proc = subprocess.run(
        [sys.executable, "-m", "polewatch.cli", "demo", "--duration", "8", "--port", str(port), "--var", str(tmp_path)],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert f"http://127.0.0.1:{port}" in proc.stdout
    assert "Authorization: Bearer pw_" in proc.stdout
    line = next(l for l in proc.stdout.splitlines() if l.startswith("summary "))
    summary = json.loads(line.removeprefix("summary "))
    assert summary["windows_published"] > 0
    assert summary["windows_published"] == summary["windows_stored"]
    assert summary["poles_stored"] > 0
    assert set(summary["per_machine"]) == {"fan-1", "pump-2", "mill-3"}
    assert (tmp_path / "demo.db").exists()
