"""/metrics read back by prometheus_client's own text parser (a peer of the exposition code)."""
from __future__ import annotations

from prometheus_client.parser import text_string_to_metric_families


def _samples(text: str) -> dict[tuple[str, tuple], float]:
    return {(s.name, tuple(sorted(s.labels.items()))): s.value
            for fam in text_string_to_metric_families(text) for s in fam.samples}


def test_request_counts_and_latency_histogram_match_the_requests_made(api):
    for _ in range(3):
        assert api.get("/api/v1/machines").status_code == 200
    assert api.get("/api/v1/machines/999999").status_code == 404
    resp = api.get("/metrics")
    assert resp.status_code == 200 and resp.headers["content-type"].startswith("text/plain")
    s = _samples(resp.text)
    ok = (("method", "GET"), ("route", "/api/v1/machines"), ("status", "200"))
    assert s[("polewatch_http_requests_total", ok)] == 3
    missing = [k for k in s if k[0] == "polewatch_http_requests_total" and ("status", "404") in k[1]]
    assert len(missing) == 1 and dict(missing[0][1])["route"] == "/api/v1/machines/{machine_id}"
    route = (("method", "GET"), ("route", "/api/v1/machines"))
    assert s[("polewatch_http_request_duration_seconds_count", route)] == 3
    assert s[("polewatch_http_request_duration_seconds_bucket", (("le", "+Inf"), *route))] == 3
    buckets = sorted((float(dict(k[1])["le"]), v) for k, v in s.items()
                     if k[0] == "polewatch_http_request_duration_seconds_bucket" and dict(k[1])["route"] == "/api/v1/machines")
    assert [v for _, v in buckets] == sorted(v for _, v in buckets), "cumulative buckets must not decrease"
    assert s[("polewatch_agents_present", ())] == 0  # presence off in this app


def test_each_app_has_its_own_registry(api, db_url):
    from fastapi.testclient import TestClient

    from service.api.app import create_app
    from service.api.settings import Settings

    api.get("/api/v1/machines")
    with TestClient(create_app(Settings(db_url=db_url, presence=False))) as other:
        text = other.get("/metrics", headers=api.h()).text
    s = _samples(text)
    # the other app has observed no request yet (its scrape is counted after it renders)
    assert not any(k[0] == "polewatch_http_requests_total" for k in s)
