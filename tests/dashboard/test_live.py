"""Live waterfall and orbit: window frames published on a real Zenoh session (loopback) reach the
dashboard's per-machine subscriber; the spectrum peak sits at the whirl frequency with its sign, the
orbit radius is the amplitude (the live route still carries the raw orbit; the page draws the
1X-filtered orbit of a stored window instead)."""
from __future__ import annotations

import threading
import time

import httpx
import numpy as np
import pytest

from schemas import keys
from schemas.bus import free_tcp_port, open_session
from schemas.wire import TransientState, WindowHeader, encode_window
from tests.dashboard.conftest import CHROMIUM, CHROMIUM_ARGS, browser_missing, shot
from tests.dashboard.seed import FS, SITE, T0_NS, N

F_WHIRL = 30.0  # [Hz], forward
AMP = 20e-6  # [m]


@pytest.fixture(scope="module")
def live_server(store, tokens):
    import uvicorn

    from service.api.app import create_app, stop_streams
    from service.api.settings import Settings

    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    port = free_tcp_port()
    app = create_app(Settings(db_url=store["url"], zenoh_listen=[endpoint], stream_poll_s=0.2))
    srv = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", timeout_graceful_shutdown=2))
    th = threading.Thread(target=srv.run, daemon=True)
    th.start()
    deadline = time.monotonic() + 20
    while not srv.started and time.monotonic() < deadline:
        time.sleep(0.05)
    assert srv.started
    yield f"http://127.0.0.1:{port}", endpoint
    stop_streams(app)
    srv.should_exit = True
    th.join(15)


def _frame(seq: int, speed: float) -> bytes:
    t = (seq * N + np.arange(N)) / FS
    x = AMP * np.cos(2 * np.pi * F_WHIRL * t)
    y = AMP * np.sin(2 * np.pi * F_WHIRL * t)
    h = WindowHeader(site=SITE, machine="fan-2", point="brg-right", seq=100 + seq, t0_ns=T0_NS + int(t[0] * 1e9), fs=FS, n=N,
                     channels=["x", "y"], units=["m", "m"], speed_rpm=speed, state=TransientState.startup)
    return encode_window(h, np.vstack([x, y]))


def _live(base, token, mid):
    r = httpx.get(f"{base}/api/v1/dashboard/machines/{mid}/live", headers={"Authorization": f"Bearer {token}"}, timeout=10)
    r.raise_for_status()
    return r.json()


def test_published_windows_feed_waterfall_and_orbit(live_server, tokens):
    base, endpoint = live_server
    tok = tokens["viewer"]
    mid = next(m["id"] for m in httpx.get(f"{base}/api/v1/machines", headers={"Authorization": f"Bearer {tok}"}).json()["items"]
               if m["name"] == "fan-2")
    assert _live(base, tok, mid) == {"available": True, "points": []}  # first request subscribes
    zs = open_session("peer", connect=[endpoint])
    try:
        pub = zs.declare_publisher(keys.window_key(SITE, "fan-2", "brg-right"))
        deadline = time.monotonic() + 10
        got = []
        seq = 0
        while time.monotonic() < deadline:
            pub.put(_frame(seq, 1000.0 + 100 * seq))
            seq += 1
            time.sleep(0.05)
            got = _live(base, tok, mid)["points"]
            if got and len(got[0]["rows"]) >= 5:
                break
        assert got and len(got[0]["rows"]) >= 5, "no windows reached the dashboard"
        pt = got[0]
        f = np.array(pt["freqs_hz"])
        for row in pt["rows"]:
            assert f[int(np.argmax(row["psd_db"]))] == pytest.approx(F_WHIRL, abs=2 * FS / N)
        r = np.hypot(pt["orbit"]["x_um"], pt["orbit"]["y_um"])
        np.testing.assert_allclose(r, AMP * 1e6, rtol=1e-3)  # float32 on the wire
        speeds = [row["speed_rpm"] for row in pt["rows"]]
        assert speeds == sorted(speeds)

        if browser_missing():
            return
        from playwright.sync_api import sync_playwright

        with sync_playwright() as pw:
            b = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
            page = b.new_page(viewport={"width": 1400, "height": 1000})
            page.goto(base + "/")
            page.fill("#token", tok)
            page.click("#login")
            page.wait_for_selector("#fleet tbody tr.machine-row")
            page.goto(f"{base}/#/machine/{mid}")
            page.wait_for_function("() => { const d = document.getElementById('waterfall').data;"
                                   " return d && d.some(t => t.type === 'heatmap'); }", timeout=10_000)
            # the page's orbit is the 1X-filtered one of a stored window (test_run_page_browser.py), no
            # longer these frames' raw samples: fan-2's stored windows have no 1X vectors, so it says so
            page.wait_for_function("() => document.getElementById('machine-orbit-note').textContent.includes('window')",
                                   timeout=10_000)
            assert page.locator("#machine-orbit-window option").count() >= 1
            shot(page, "machine-live")
            b.close()
    finally:
        zs.close()
