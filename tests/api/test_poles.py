"""Pole history of one machine: filters, keyset pages, downsampling checked against numpy on the same rows."""
from __future__ import annotations

import numpy as np
import pytest

from schemas.wire import Quality
from tests.api.conftest import DT, T0, store_window

SEQS = 40


def _fill(sessions):
    rng = np.random.default_rng(7)
    truth = []
    with sessions() as s:
        for seq in range(SEQS):
            rpm = 600.0 + 60.0 * seq  # a startup ramp
            f1, z1 = 30.0 + rng.normal(0, 0.5), 0.05 + rng.normal(0, 0.005)
            f2, z2 = 80.0 + rng.normal(0, 0.5), 0.02 + rng.normal(0, 0.002)
            q = [Quality.clipping] if seq % 10 == 9 else []
            store_window(s, "plant", "pump1", "de", seq, speed_rpm=rpm, poles={"x": [(1, f1, z1), (2, f2, z2)]}, quality=q)
            truth += [(seq, rpm, 1, f1, z1, not q), (seq, rpm, 2, f2, z2, not q)]
        store_window(s, "plant", "pump2", "de", 0, poles={"x": [(1, 99.0, 0.1)]})
    return truth


def _pump1(api):
    return next(m["id"] for m in api.get("/api/v1/machines").json()["items"] if m["name"] == "pump1")


def _iso(t_ns: int) -> str:
    from service.store.times import ns_to_datetime as ns_to_dt

    return ns_to_dt(t_ns).isoformat()


def test_history_filters(api):
    truth = _fill(api.sessions)
    mid = _pump1(api)
    r = api.get(f"/api/v1/machines/{mid}/poles", params={"limit": 10000})
    assert r.status_code == 200
    items = r.json()["items"]
    assert len(items) == len(truth) and r.json()["next_cursor"] is None
    assert all(i["point"] == "de" for i in items)
    got = sorted((i["t_ns"], i["mode"], i["f_hz"]) for i in items)
    want = sorted((T0 + seq * DT, mode, f) for seq, _, mode, f, _, _ in truth)
    assert got == want

    params = {"start": _iso(T0 + 5 * DT), "end": _iso(T0 + 15 * DT), "mode": [2], "speed_min_rpm": 900,
              "speed_max_rpm": 1260, "ok_only": True}
    items = api.get(f"/api/v1/machines/{mid}/poles", params=params).json()["items"]
    want = [(seq, f) for seq, rpm, mode, f, _, ok in truth
            if 5 <= seq < 15 and mode == 2 and 900 <= rpm <= 1260 and ok]
    assert [(round((i["t_ns"] - T0) / DT), i["f_hz"]) for i in items] == want
    assert len(want) > 3


def test_keyset_pages_cover_everything_once(api):
    truth = _fill(api.sessions)
    mid = _pump1(api)
    seen, cursor, pages = [], None, 0
    while True:
        params = {"limit": 7} | ({"cursor": cursor} if cursor else {})
        body = api.get(f"/api/v1/machines/{mid}/poles", params=params).json()
        seen += [(i["t_ns"], i["mode"]) for i in body["items"]]
        pages += 1
        cursor = body["next_cursor"]
        if cursor is None:
            break
    assert pages == -(-len(truth) // 7)
    assert len(seen) == len(set(seen)) == len(truth)
    assert api.get(f"/api/v1/machines/{mid}/poles", params={"cursor": "garbage"}).status_code == 400


def test_downsampling_means_match_numpy(api):
    truth = _fill(api.sessions)
    mid = _pump1(api)
    body = api.get(f"/api/v1/machines/{mid}/poles", params={"bucket_s": 10, "mode": [1]}).json()
    assert body["bucket_s"] == 10
    rows = body["items"]
    assert len(rows) == SEQS // 10
    f = np.array([t[3] for t in truth if t[2] == 1])
    z = np.array([t[4] for t in truth if t[2] == 1])
    for k, row in enumerate(rows):
        assert row["n"] == 10
        assert row["t_ns"] == T0 + 10 * k * DT
        np.testing.assert_allclose(row["f_hz"], f[10 * k: 10 * k + 10].mean(), rtol=1e-12)
        np.testing.assert_allclose(row["zeta"], z[10 * k: 10 * k + 10].mean(), rtol=1e-12)
        assert row["ok"] is False  # every bucket holds one clipped window


def test_downsampled_pages_hold_whole_buckets(api):
    _fill(api.sessions)
    mid = _pump1(api)
    full = api.get(f"/api/v1/machines/{mid}/poles", params={"bucket_s": 5}).json()["items"]
    assert len(full) == 2 * SEQS // 5  # two modes per bucket
    paged, cursor = [], None
    while True:
        params = {"bucket_s": 5, "limit": 3} | ({"cursor": cursor} if cursor else {})
        body = api.get(f"/api/v1/machines/{mid}/poles", params=params).json()
        assert len(body["items"]) == 2  # a 3-row page would cut a 2-series bucket
        paged += body["items"]
        cursor = body["next_cursor"]
        if cursor is None:
            break
    key = [(r["t_ns"], r["mode"], r["n"]) for r in full]
    assert [(r["t_ns"], r["mode"], r["n"]) for r in paged] == key
    # PostgreSQL may sum a bucket in another order in another query: equal to the last bits
    assert [r["f_hz"] for r in paged] == pytest.approx([r["f_hz"] for r in full], rel=1e-12)


def test_bad_ranges_are_400(api):
    _fill(api.sessions)
    mid = _pump1(api)
    r = api.get(f"/api/v1/machines/{mid}/poles", params={"speed_min_rpm": 10, "speed_max_rpm": 5})
    assert r.status_code == 400 and "speed" in r.json()["detail"]
    assert api.get("/api/v1/machines/424242/poles").status_code == 404
