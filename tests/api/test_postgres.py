"""The API on PostgreSQL (partitioned pole table): the SQLite tests' key flows again, plus the database
going down and coming back through a TCP proxy. Needs POLEWATCH_TEST_PG_URL (CI sets it); skipped with
a message otherwise (see tests/pgfixture.py)."""
from __future__ import annotations

import httpx
import pytest
from sqlalchemy.engine import make_url

from service.api.settings import Settings
from service.store.partitions import forget_partitions
from tests.api import test_alarms, test_fleet, test_machines, test_poles, test_stream
from tests.api.conftest import _tokens
from tests.api.live import TcpProxy, serve

pytestmark = pytest.mark.postgres


@pytest.fixture
def db_url(fresh_pg_database):  # overrides the SQLite db_url of conftest
    forget_partitions()
    return fresh_pg_database


test_pg_state = test_machines.test_state_latest_modes_and_quality
test_pg_since = test_machines.test_since_cursor_returns_only_updated_machines
test_pg_history = test_poles.test_history_filters
test_pg_pages = test_poles.test_keyset_pages_cover_everything_once
test_pg_downsampling = test_poles.test_downsampling_means_match_numpy
test_pg_bucket_pages = test_poles.test_downsampled_pages_hold_whole_buckets
test_pg_fleet = test_fleet.test_fleet_filters
test_pg_aggregates = test_fleet.test_fleet_aggregates_match_numpy
test_pg_export = test_fleet.test_csv_and_parquet_exports_hold_the_same_rows_as_the_json_pages
test_pg_ack = test_alarms.test_viewer_cannot_acknowledge_operator_can_idempotently
test_pg_events = test_alarms.test_event_log_cursor
test_pg_sse_resume = test_stream.test_sse_resume_delivers_missed_alarms_exactly_once
ruled = test_stream.ruled
try:  # without schemathesis only the contract test is skipped, not this whole module
    from tests.api import test_openapi_fuzz

    test_pg_openapi_contract = test_openapi_fuzz.test_openapi_contract
    fuzz_app = test_openapi_fuzz.fuzz_app
except pytest.skip.Exception:
    pass


def test_pg_down_is_503_and_recovers(db_url, sessions):
    tokens = _tokens(sessions)
    url = make_url(db_url)
    proxy = TcpProxy(url.host or "127.0.0.1", url.port or 5432).start()
    via_proxy = url.set(host="127.0.0.1", port=proxy.port).render_as_string(hide_password=False)
    try:
        with serve(Settings(db_url=via_proxy, presence=False, db_retry_s=0)) as (base, _app):
            with httpx.Client(base_url=base, timeout=30) as http:
                h = {"Authorization": f"Bearer {tokens['viewer']}"}
                assert http.get("/api/v1/machines", headers=h).status_code == 200
                proxy.stop()
                for _ in range(3):  # pooled connections are dead, new ones refused: never a 500
                    r = http.get("/api/v1/machines", headers=h)
                    assert r.status_code == 503, r.text
                    assert r.json()["detail"].startswith("database unavailable")
                assert http.get("/healthz").json()["database"] == "unavailable"
                proxy.start()
                r = http.get("/api/v1/machines", headers=h)
                assert r.status_code == 200 and r.json() == {"items": []}
                assert http.get("/healthz").json()["database"] == "ok"
    finally:
        proxy.stop()
