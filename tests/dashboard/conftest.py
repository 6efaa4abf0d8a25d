"""Fixtures for the dashboard tests: a seeded SQLite store, the real API under uvicorn in a thread,
and headless Chromium driven by Playwright (tests marked ``browser`` skip when either is missing)."""
from __future__ import annotations

import os
import shutil
import threading
import time
from pathlib import Path

import pytest

CHROMIUM = os.environ.get("POLEWATCH_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts" / "dashboard"


def browser_missing() -> str | None:
    if not (Path(CHROMIUM).is_file() and os.access(CHROMIUM, os.X_OK)) and shutil.which(CHROMIUM) is None:
        return f"headless Chromium not found at {CHROMIUM} (apt-get install -y chromium)"
    try:
        import playwright.sync_api  # noqa: F401 (only probes that it is installed)
    except ImportError:
        return "Python playwright is not installed (pip install playwright; no `playwright install` needed)"
    return None


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    from service.store.db import init_db, make_engine, session_factory
    from tests.dashboard.seed import seed_fleet
    from tests.dashboard.seed_runs import seed_runs

    path = tmp_path_factory.mktemp("dash") / "store.db"
    url = f"sqlite:///{path}"
    engine = make_engine(url)
    init_db(engine)
    sf = session_factory(engine)
    with sf() as s:
        written = seed_fleet(s)
        written["runs"] = seed_runs(s)
    yield {"url": url, "sessions": sf, "written": written}
    engine.dispose()


@pytest.fixture(scope="module")
def tokens(store):
    from service.api.auth import create_token

    with store["sessions"]() as s:
        return {role: create_token(s, role, f"{role}-user") for role in ("viewer", "operator", "engineer")}


@pytest.fixture(scope="module")
def server(store, tokens):
    import uvicorn

    from schemas.bus import free_tcp_port
    from service.api.app import create_app
    from service.api.settings import Settings

    port = free_tcp_port()
    app = create_app(Settings(db_url=store["url"], presence=False, stream_poll_s=0.2, stream_ping_s=5.0))
    srv = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", lifespan="on",
                                           timeout_graceful_shutdown=2))
    th = threading.Thread(target=srv.run, name="api-under-test", daemon=True)
    th.start()
    deadline = time.monotonic() + 15
    while not srv.started and time.monotonic() < deadline:
        time.sleep(0.05)
    assert srv.started, "the API did not start"
    yield f"http://127.0.0.1:{port}"
    from service.api.app import stop_streams

    stop_streams(app)  # open SSE responses would hold the shutdown
    srv.should_exit = True
    th.join(15)


@pytest.fixture(scope="module")
def browser():
    reason = browser_missing()
    if reason:
        pytest.skip(reason)
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
        yield b
        b.close()


@pytest.fixture
def page_for(browser, server, tokens):
    """page_for(role) -> a logged-in page on the fleet view; closed after the test."""
    pages, opened = [], []

    def _open(role: str):
        ctx = browser.new_context(viewport={"width": 1400, "height": 1000})
        page = ctx.new_page()
        errors: list[str] = []
        page.on("pageerror", lambda exc: errors.append(str(exc)))
        page.errors = errors
        external: list[str] = []

        def _only_loopback(route):
            # the plant has no internet: any request that leaves the API's host is a defect
            if route.request.url.startswith(server):
                route.continue_()
            else:
                external.append(route.request.url)
                route.abort()

        ctx.route("**/*", _only_loopback)
        page.external = external
        page.goto(server + "/")
        page.fill("#token", tokens[role])
        page.click("#login")
        page.wait_for_selector("#fleet tbody tr.machine-row", timeout=10_000)
        pages.append(ctx)
        opened.append(page)
        return page

    yield _open
    for ctx in pages:
        ctx.close()
    for p in opened:
        assert not p.external, f"the dashboard tried to reach other hosts: {p.external}"


def shot(page, name: str) -> Path:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    out = ARTIFACTS / f"{name}.png"
    page.screenshot(path=str(out), full_page=True)
    return out
