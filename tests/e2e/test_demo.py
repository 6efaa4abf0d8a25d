"""`polewatch demo --duration S` exits 0 with a summary in which published == stored; over a whole
machine cycle the nominal fan-1 raises no alarm and mill-3's preload leaves the healthy region."""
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


def _fan_cycle_done(sf, machine_id: int) -> bool:
    """fan-1 has a stopped window after a coastdown one: a whole startup-hold-coastdown cycle is in."""
    from sqlalchemy import func, select

    from service.store import models as m

    with sf() as s:
        first_coast = s.scalar(select(func.min(m.Window.seq)).join(m.Point).where(
            m.Point.machine_id == machine_id, m.Window.state == "coastdown"))
        if first_coast is None:
            return False
        return s.scalar(select(func.count()).select_from(m.Window).join(m.Point).where(
            m.Point.machine_id == machine_id, m.Window.state == "stopped", m.Window.seq > first_coast)) > 0


def test_demo_cycle_raises_the_healthy_region_on_mill3_only(tmp_path):
    """#16: over a whole cycle the nominal fan-1 raises no alarm at all, while mill-3's preloaded
    first mode (44 Hz in y) leaves the healthy region. Before the rule picked the first mode by its
    frequency band, fan-1 raised "first mode: healthy region" on a spurious pole (f ~30 Hz, zeta
    ~0.4) that took tracker id 0 after the missing-pulse windows near 5000 rpm."""
    import threading

    from polewatch.demo import DemoConfig, run_demo
    from service.alarms import active_alarms, list_alarms, list_events, list_rules
    from service.store.db import make_engine, session_factory
    from service.store.machines import find_machine
    from tests.helpers.wait import wait_until

    stop = threading.Event()
    info: dict = {}
    cfg = DemoConfig(var_dir=tmp_path, speedup=20.0, api=False)
    th = threading.Thread(target=lambda: info.setdefault("summary", run_demo(cfg, stop=stop, on_ready=info.update)))
    th.start()
    try:
        assert wait_until(lambda: "db" in info, timeout=120), "the demo did not start"
        engine = make_engine(info["db"])
        sf = session_factory(engine)

        def fan_id():
            with sf() as s:
                return find_machine(s, "demo", "fan-1")

        assert wait_until(lambda: fan_id() is not None, timeout=60)
        fan = fan_id()
        # the simulated state decides, not the clock: 310 s of machine time, ~16 s at 20x when idle
        assert wait_until(lambda: _fan_cycle_done(sf, fan), timeout=400, step=0.5), "fan-1 never finished a cycle"
    finally:
        stop.set()
        th.join(120)
    assert not th.is_alive()
    # (published == stored is the other tests' business: at 20x a loaded worker may still lag here;
    # the alarms below are judged on every window that was stored, the whole cycle at least)
    with sf() as s:
        rules = {r.name: r.id for r in list_rules(s)}
        region = rules["first mode: healthy region"]
        mill = find_machine(s, "demo", "mill-3")
        assert active_alarms(s, machine_id=fan) == []
        fan_events = [e for e in list_events(s, machine_id=fan, limit=1000) if e.event == "activate"]
        assert fan_events == [], [e.message for e in fan_events]
        # the rules did look at fan-1's first mode: both channels evaluated, last value inside
        fan_region = [a for a in list_alarms(s, machine_id=fan) if a.rule_id == region]
        assert sorted(a.channel for a in fan_region) == ["x", "y"]
        assert all(a.value is not None and a.value < 1.0 for a in fan_region), [a.value for a in fan_region]
        mill_events = [e for e in list_events(s, machine_id=mill, limit=1000)
                       if e.event == "activate" and e.rule_id == region]
        assert mill_events and {e.channel for e in mill_events} == {"y"}, [e.message for e in mill_events]
        assert all(e.value > 3.0 for e in mill_events)  # 44.3 Hz: (44.3 - 37.4) / 2 Hz ~ 3.4
    engine.dispose()
