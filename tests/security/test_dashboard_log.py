"""The dashboard in real Chromium against a real `polewatch serve` whose log goes to a file: after
login, live stream (with tickets), a revocation and a re-login, the log holds no token or ticket."""
from __future__ import annotations

import os
import shutil
from pathlib import Path

import httpx
import pytest

from .apiproc import start_api, stop_api, wait_until

CHROMIUM = os.environ.get("POLEWATCH_CHROMIUM", "/usr/bin/chromium")
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking"]


def _missing() -> str | None:
    if not Path(CHROMIUM).is_file() and shutil.which(CHROMIUM) is None:
        return f"headless Chromium not found at {CHROMIUM}"
    try:
        import playwright.sync_api  # noqa: F401 (only probes that it is installed)
    except ImportError:
        return "Python playwright is not installed"
    return None


@pytest.mark.skipif(_missing() is not None, reason=str(_missing()))
@pytest.mark.timeout(180)
def test_the_api_log_after_a_dashboard_session_holds_no_credential(tmp_path):
    from playwright.sync_api import sync_playwright

    api = start_api(tmp_path)
    try:
        r = httpx.post(f"{api.base}/api/v1/tokens", headers=api.h("admin"), json={"role": "operator", "name": "op"})
        op_id, op_token = r.json()["id"], r.json()["token"]
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
            try:
                page = browser.new_page()
                page.route("**/*", lambda route: route.continue_() if route.request.url.startswith(api.base)
                           else route.abort())
                page.goto(api.base + "/")
                page.fill("#token", op_token)
                page.click("#login")
                page.wait_for_selector("#live.live.on", timeout=30_000)  # the SSE stream is open (ticket)
                # revoke: the open stream ends, the page goes back to the login form
                assert httpx.delete(f"{api.base}/api/v1/tokens/{op_id}", headers=api.h("admin")).status_code == 200
                page.wait_for_selector("#login-view:not([hidden])", timeout=30_000)
                page.fill("#token", api.tokens["viewer"])
                page.click("#login")
                page.wait_for_selector("#live.live.on", timeout=30_000)
            finally:
                browser.close()
    finally:
        stop_api(api)
    log = api.log_text()
    assert wait_until(lambda: "ticket=***" in api.log_text(), 5), log[-2000:]  # stream URLs were logged, masked
    for token in (op_token, *api.tokens.values()):
        assert token not in log
    assert "pwt_" not in log and "access_token" not in log
