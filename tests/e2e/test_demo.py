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
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("summary "))
    summary = json.loads(line.removeprefix("summary "))
    assert summary["windows_published"] > 0
    assert summary["windows_published"] == summary["windows_stored"]
    assert summary["poles_stored"] > 0
    assert set(summary["per_machine"]) == {"fan-1", "pump-2", "mill-3"}
    assert (tmp_path / "demo.db").exists()


def test_demo_api_lists_three_machines_with_poles_at_the_model_natural_frequency(tmp_path):
    import threading
    import time

    import httpx
    import numpy as np

    from polewatch.demo import DemoConfig, run_demo
    from service.physics import campbell

    f1 = float(campbell("seed-a", [0.0]).freq_hz[0, 0])  # the simulator's first natural frequency
    port = free_tcp_port()
    stop = threading.Event()
    info: dict = {}
    cfg = DemoConfig(port=port, var_dir=tmp_path, speedup=5.0)
    th = threading.Thread(target=lambda: info.setdefault("summary", run_demo(cfg, stop=stop, on_ready=info.update)))
    th.start()
    try:
        deadline = time.monotonic() + 60
        while "token" not in info and time.monotonic() < deadline:
            time.sleep(0.1)
        auth = {"Authorization": f"Bearer {info['token']}"}
        api = info["api"]

        def fan_poles():
            machines = httpx.get(f"{api}/api/v1/machines", headers=auth, timeout=10).json()["items"]
            fan = next((m for m in machines if m["name"] == "fan-1"), None)
            if fan is None:
                return machines, []
            return machines, httpx.get(f"{api}/api/v1/machines/{fan['id']}/poles", params={"mode": 0, "limit": 1000},
                                       headers=auth, timeout=10).json()["items"]

        # wait on the simulated state, not the clock: the fan's startup is past 5000 rpm (~100 s of
        # the 140 s ramp), whatever the wall time this takes on a shared machine
        deadline = time.monotonic() + 300
        machines, poles = fan_poles()
        while not any(p["speed_rpm"] >= 5000 for p in poles) and time.monotonic() < deadline:
            time.sleep(0.5)
            machines, poles = fan_poles()
        assert any(p["speed_rpm"] >= 5000 for p in poles), "the fan's startup never passed 5000 rpm"
        assert sorted(m["name"] for m in machines) == ["fan-1", "mill-3", "pump-2"]
        f = np.array([p["f_hz"] for p in poles])
        assert f.size >= 20
        assert abs(np.median(f) - f1) / f1 < 0.05, (np.median(f), f1)
    finally:
        stop.set()
        th.join(90)
    assert info["summary"].windows_published == info["summary"].windows_stored
