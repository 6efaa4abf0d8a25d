"""The FastAPI application factory: ``create_app(Settings()) -> FastAPI``.

Everything under ``/api/v1`` needs a bearer token (:mod:`service.api.auth`); ``/healthz`` does not.
``/`` is left to the web dashboard: ``service/api/dashboard/`` (or ``Settings.dashboard_dir``) is served
there when it exists.
"""
from __future__ import annotations

import asyncio
import gc
import logging
from contextlib import asynccontextmanager
from datetime import UTC, datetime
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import PlainTextResponse
from fastapi.staticfiles import StaticFiles
from sqlalchemy import text

from schemas.api import Health, Problem
from service.alarms import store as alarm_store
from service.api.auth import Viewer
from service.api.db import Database
from service.api.errors import DB_UNAVAILABLE, DatabaseUnavailable, install_error_handlers, reason
from service.api.hardening import RequestGuard, SecurityHeaders, install_log_redaction
from service.api.metrics import BodyLimitMiddleware, Metrics, MetricsMiddleware
from service.api.presence import Notifier, Presence
from service.api.routers import agents, alarms, classes, fleet, machines, poles, rules, stream, tokens
from service.api.routers import diagnosis_stream as diagnosis_stream_router  # issue #16, publish
from service.api.routers import models as machine_models_router  # issue #16 (jobs)
from service.api.routers import orders as orders_router
from service.api.routers import runs as runs_router  # issue #16, publish
from service.api.routers import samples as samples_router  # issue #16, archive
from service.api.settings import Settings

log = logging.getLogger("polewatch.api")

DEFAULT_DASHBOARD = Path(__file__).resolve().parent / "dashboard"

TAGS = [
    {"name": "machines", "description": "Machines, measurement points and the compact per-machine state for SCADA polling "
     "(ETag / If-None-Match -> 304, `since` cursor)."},
    {"name": "poles", "description": "Pole (eigenvalue) history of one machine: f [Hz] and damping ratio zeta [-] per "
     "tracked mode, time and speed ranges, downsampling, keyset pagination."},
    {"name": "fleet", "description": "Fleet-wide pole queries across sites and machine types, per-machine aggregates, "
     "CSV and Parquet export."},
    {"name": "alarms", "description": "ISA-18.2 alarms: list, active, acknowledge (idempotent), shelve; the event log."},
    {"name": "rules", "description": "Alarm rule CRUD (engineer role)."},
    {"name": "classes", "description": "Reference classes (healthy / fault Gaussians) used by distance rules (engineer role)."},
    {"name": "stream", "description": "Live alarm events: Server-Sent Events with Last-Event-ID resume, and WebSocket. "
     "Both read the database event log, so a resumed stream misses nothing and repeats nothing."},
    {"name": "runs", "description": "Runs (startups, coastdowns) with their diagnosis status, cause and gain; a run's "
     "diagnosis report (the `polewatch diagnose` JSON). New diagnoses stream on GET /stream/diagnoses."},
    {"name": "agents", "description": "Edge agents present on the Zenoh bus (liveliness tokens)."},
    {"name": "tokens", "description": "Bearer tokens and roles: viewer < operator < engineer < admin (admin role)."},
    {"name": "ops", "description": "Health and Prometheus metrics."},
]


COMMON_RESPONSES = {
    400: {"description": "a value the store cannot hold (e.g. an id beyond its integer range)", "model": Problem},
    401: {"description": "missing, unknown or revoked bearer token", "model": Problem},
    403: {"description": "the token's role is too small for this operation", "model": Problem},
    413: {"description": "request body larger than the limit", "model": Problem},
    503: {"description": "database unavailable; retry (see Retry-After)", "model": Problem},
}


def _operation_id(route) -> str:
    """Readable, stable operationIds for generated clients: '<tag>_<function>', e.g. 'alarms_ack'."""
    return f"{route.tags[0]}_{route.name}" if route.tags else route.name


def _version() -> str:
    try:
        return version("polewatch")
    except PackageNotFoundError:
        return "0+unknown"


def stop_streams(app: FastAPI) -> None:
    """End every open SSE/WebSocket stream (thread-safe). Call before stopping a uvicorn server that runs
    outside the main thread, where uvicorn cannot tell streams that it is shutting down."""
    loop = getattr(app.state, "loop", None)
    if loop is not None and not loop.is_closed():
        loop.call_soon_threadsafe(app.state.closing.set)


def _expire_shelves_once(app: FastAPI) -> list:
    with app.state.db.session() as s:
        events = alarm_store.expire_shelves(s, now=datetime.now(UTC))
        s.commit()
    return events


async def _expire_shelves_forever(app: FastAPI) -> None:
    """Timed shelving ends by itself: unshelve what is due every ``shelve_check_s`` seconds."""
    period = app.state.settings.shelve_check_s
    while True:
        await asyncio.sleep(period)
        try:
            events = await asyncio.to_thread(_expire_shelves_once, app)
        except (*DB_UNAVAILABLE, DatabaseUnavailable) as exc:
            log.warning("shelving expiry skipped, database unavailable: %s", exc)
            continue
        except RuntimeError as exc:
            # the interpreter (or the loop running this app) is ending and its thread pool is gone:
            # nothing is left to unshelve for, and a traceback per period would bury the real logs
            if "after shutdown" in str(exc) or app.state.closing.is_set():
                log.info("shelving expiry stopped: %s", exc)
                return
            log.exception("shelving expiry failed")
            continue
        except Exception:  # never let the loop die: shelved alarms would stay shelved
            log.exception("shelving expiry failed")
            continue
        if events:
            app.state.notifier.notify()
            if app.state.presence is not None:
                app.state.presence.publish_alarm_events(events)


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()
    metrics = Metrics()
    notifier = Notifier()
    presence = Presence(notifier) if settings.presence else None

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        app.state.loop = asyncio.get_running_loop()
        # Move start-up objects out of the collector's reach: full collections over them were the p95
        # tail of paged queries (bench/store.py, docs/store-and-alarms.md).
        gc.collect()
        gc.freeze()
        notifier.bind(app.state.loop)
        if presence is not None:
            await asyncio.to_thread(presence.start, settings.zenoh_mode, settings.zenoh_listen, settings.zenoh_connect,
                                    settings.zenoh_config)
        expiry = asyncio.create_task(_expire_shelves_forever(app))
        try:
            yield
        finally:
            app.state.closing.set()
            expiry.cancel()
            if presence is not None:
                try:
                    await asyncio.to_thread(presence.stop)
                except RuntimeError:  # the executor is gone when the interpreter is shutting down
                    presence.stop()
            app.state.db.dispose()

    app = FastAPI(
        title=settings.title,
        version=_version(),
        description="Condition monitoring of rotating machinery by AR/ARX pole estimation. SI units (Hz, damping "
        "ratio), speed in rpm where a name says `_rpm`, UTC ISO-8601 times. Authenticate with "
        "`Authorization: Bearer <token>` (create one with `polewatch token create --role viewer`).",
        openapi_tags=TAGS,
        lifespan=lifespan,
        generate_unique_id_function=_operation_id,
    )
    app.state.settings = settings
    app.state.db = Database(settings.db_url, settings.db_retry_s)
    app.state.presence = presence
    app.state.notifier = notifier
    app.state.metrics = metrics
    app.state.closing = asyncio.Event()

    install_error_handlers(app)
    app.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_body_bytes)
    app.add_middleware(MetricsMiddleware, metrics=metrics)
    # outermost: no body is read without a live token, within a deadline, and only finite numbers pass
    app.add_middleware(RequestGuard, max_bytes=settings.max_body_bytes, body_timeout_s=settings.body_timeout_s)
    app.add_middleware(SecurityHeaders)
    install_log_redaction()

    metrics.gauge("polewatch_agents_present", "Edge agents with a live liveliness token.",
                  lambda: presence.count_present() if presence is not None else 0)

    @app.get("/healthz", response_model=Health, tags=["ops"], summary="Liveness and dependencies (no token)",
             description="Always 200 while the process serves; `status` says whether the database and Zenoh are usable.")
    def healthz() -> Health:
        db_state, db_err = "ok", None
        try:
            with app.state.db.session() as s:
                s.execute(text("SELECT 1"))
        except (*DB_UNAVAILABLE, DatabaseUnavailable) as exc:
            db_state, db_err = "unavailable", reason(exc)
        if presence is None:
            z_state, z_err = "off", None
        else:
            z_state, z_err = ("ok", None) if presence.running else ("error", presence.error)
        degraded = db_state != "ok" or z_state == "error"
        return Health(status="degraded" if degraded else "ok", database=db_state, database_error=db_err,
                      zenoh=z_state, zenoh_error=z_err, version=app.version)

    @app.get("/metrics", response_class=PlainTextResponse, tags=["ops"], summary="Prometheus metrics (viewer token)",
             responses={200: {"content": {"text/plain": {}}}, **COMMON_RESPONSES})
    def prometheus(_: Viewer) -> PlainTextResponse:
        return PlainTextResponse(metrics.render(), media_type="text/plain; version=0.0.4")

    for r in (machines, poles, fleet, alarms, rules, classes, stream, agents, tokens):
        app.include_router(r.router, responses=COMMON_RESPONSES)
    app.include_router(runs_router.router, responses=COMMON_RESPONSES)  # issue #16, publish
    app.include_router(diagnosis_stream_router.router, responses=COMMON_RESPONSES)  # issue #16, publish
    app.include_router(samples_router.router, responses=COMMON_RESPONSES)  # issue #16, archive
    app.include_router(machine_models_router.router, responses=COMMON_RESPONSES)  # issue #16 (jobs)
    app.include_router(orders_router.router, responses=COMMON_RESPONSES)  # issue #16 (H2 orders)
    app.openapi_tags = [*(app.openapi_tags or []), orders_router.TAG]

    # --- dashboard hook (owner: dashboard, issue #8): its data routes + the built app at "/" (last: catch-all)
    if settings.dashboard_dir is None and (DEFAULT_DASHBOARD / "__init__.py").is_file():
        from service.api.dashboard import mount as mount_dashboard

        mount_dashboard(app, settings)
    # --- end dashboard hook
    else:
        dashboard = settings.dashboard_dir or DEFAULT_DASHBOARD
        if dashboard.is_dir():
            app.mount("/", StaticFiles(directory=dashboard, html=True), name="dashboard")
    return app
