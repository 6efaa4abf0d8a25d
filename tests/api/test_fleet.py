"""Fleet queries, aggregates and exports, checked against numpy/pyarrow on the rows that were stored."""
from __future__ import annotations

import csv
import io
from datetime import datetime

import numpy as np
import pyarrow.parquet as pq
from sqlalchemy import update

from service.store.models import Machine
from service.store.times import ns_to_datetime as ns_to_dt
from tests.api.conftest import DT, T0, store_window

FLEET = {("north", "pump1", "pump"): 30.0, ("north", "fan1", "fan"): 12.0, ("south", "pump2", "pump"): 31.0}


def _fill(sessions, n: int = 20):
    rng = np.random.default_rng(11)
    truth = []
    with sessions() as s:
        for (site, machine, type_), f0 in FLEET.items():
            for seq in range(n):
                f, z = f0 + rng.normal(0, 0.3), 0.04 + rng.normal(0, 0.004)
                f2, z2 = 3 * f0 + rng.normal(0, 0.3), 0.015 + rng.normal(0, 0.002)
                store_window(s, site, machine, "de", seq, poles={"x": [(1, f, z), (2, f2, z2)]})
                truth += [(site, machine, type_, seq, 1, f, z), (site, machine, type_, seq, 2, f2, z2)]
            s.execute(update(Machine).where(Machine.name == machine).values(type=type_))
        s.commit()
    return truth


def _iso(t_ns: int) -> str:
    from service.store.times import ns_to_datetime as ns_to_dt

    return ns_to_dt(t_ns).isoformat()


START = {"start": _iso(T0)}


def test_fleet_filters(api):
    truth = _fill(api.sessions)
    params = {**START, "machine_type": "pump", "mode": [1], "f_min_hz": 30.0, "zeta_max": 0.045,
              "end": _iso(T0 + 15 * DT), "limit": 10000}
    body = api.get("/api/v1/fleet/poles", params=params).json()
    want = sorted((m, seq, f) for site, m, t, seq, mode, f, z in truth
                  if t == "pump" and mode == 1 and f >= 30.0 and z <= 0.045 and seq < 15)
    got = sorted((i["machine"], round((i["t_ns"] - T0) / DT), i["f_hz"]) for i in body["items"])
    assert got == want and len(want) > 5
    assert {i["machine_type"] for i in body["items"]} == {"pump"}
    site = api.get("/api/v1/fleet/poles", params={**START, "site": "south", "limit": 10000}).json()["items"]
    assert {i["machine"] for i in site} == {"pump2"} and len(site) == 40
    assert api.get("/api/v1/fleet/poles").status_code == 422  # start is required
    assert api.get("/api/v1/fleet/poles", params={**START, "zeta_min": 0.5, "zeta_max": 0.1}).status_code == 400


def test_fleet_aggregates_match_numpy(api):
    truth = _fill(api.sessions)
    rows = api.get("/api/v1/fleet/aggregates", params=START).json()["items"]
    assert len(rows) == 6
    for r in rows:
        sel = [(f, z) for site, m, t, seq, mode, f, z in truth if m == r["machine"] and mode == r["mode"]]
        f, z = np.array(sel).T
        assert r["n"] == len(sel) == 20
        np.testing.assert_allclose([r["f_mean_hz"], r["f_min_hz"], r["f_max_hz"]], [f.mean(), f.min(), f.max()], rtol=1e-12)
        np.testing.assert_allclose([r["zeta_mean"], r["zeta_min"], r["zeta_max"]], [z.mean(), z.min(), z.max()], rtol=1e-12)
        assert datetime.fromisoformat(r["t_first"]) == ns_to_dt(T0)
        assert datetime.fromisoformat(r["t_last"]) == ns_to_dt(T0 + 19 * DT)


def test_fleet_aggregates_over_hours_rollup_equals_raw_and_numpy(api):
    """Windows spread over ~6 h: whole hours come from the hourly rollup, the partial ends from the
    poles; the same request with a speed range that selects everything reads every pole instead.
    Both must equal numpy on the stored rows, quality-flagged windows and the ok_only switch included."""
    rng = np.random.default_rng(5)
    hour = 3600 * DT
    truth = []
    with api.sessions() as s:
        for seq in range(90):
            machine = ("pump1", "fan1")[seq % 2]
            t0 = T0 + 1234 * DT + seq * 4 * 60 * DT  # from 08:20:34 on, every 4 min
            f, z = 30.0 + rng.normal(0, 0.3), 0.04 + rng.normal(0, 0.004)
            flagged = seq % 7 == 0
            store_window(s, "north", machine, "de", seq, t0_ns=t0, poles={"x": [(1, f, z)]},
                         quality=("clipping",) if flagged else ())
            truth.append((machine, t0, f, z, not flagged))
    for params in ({"start": _iso(T0 + 1800 * DT), "end": _iso(T0 + 5 * hour + 17 * DT)},
                   {"start": _iso(T0 + hour), "ok_only": True}):
        lo, hi = T0 + (1800 * DT if "end" in params else hour), T0 + 5 * hour + 17 * DT if "end" in params else None
        rollup = api.get("/api/v1/fleet/aggregates", params=params).json()["items"]
        raw = api.get("/api/v1/fleet/aggregates", params={**params, "speed_min_rpm": 0}).json()["items"]
        assert len(rollup) == 2
        for a, b in zip(rollup, raw):
            assert {k: v for k, v in a.items() if not isinstance(v, float)} == {
                k: v for k, v in b.items() if not isinstance(v, float)}
            np.testing.assert_allclose([v for v in a.values() if isinstance(v, float)],
                                       [v for v in b.values() if isinstance(v, float)], rtol=1e-12)
            sel = [(t, f, z) for m, t, f, z, ok in truth
                   if m == a["machine"] and t >= lo and (hi is None or t < hi) and (ok or not params.get("ok_only"))]
            t, f, z = np.array(sel).T
            assert a["n"] == len(sel)
            np.testing.assert_allclose([a["f_mean_hz"], a["f_min_hz"], a["f_max_hz"], a["zeta_mean"], a["zeta_min"],
                                        a["zeta_max"]], [f.mean(), f.min(), f.max(), z.mean(), z.min(), z.max()],
                                       rtol=1e-12)
            assert datetime.fromisoformat(a["t_first"]) == ns_to_dt(min(int(x) for x, _, _ in sel))
            assert datetime.fromisoformat(a["t_last"]) == ns_to_dt(max(int(x) for x, _, _ in sel))


def test_csv_and_parquet_exports_hold_the_same_rows_as_the_json_pages(api):
    _fill(api.sessions)
    params = {**START, "mode": [2]}
    pages, cursor = [], None
    while True:
        body = api.get("/api/v1/fleet/poles", params={**params, "limit": 13} | ({"cursor": cursor} if cursor else {})).json()
        pages += body["items"]
        cursor = body["next_cursor"]
        if cursor is None:
            break
    r = api.get("/api/v1/fleet/poles/export", params={**params, "format": "csv"})
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(r.text)))
    assert len(rows) == len(pages) == 60
    assert [(x["machine"], int(x["t_ns"]), float(x["f_hz"])) for x in rows] == \
        [(p["machine"], p["t_ns"], p["f_hz"]) for p in pages]
    r = api.get("/api/v1/fleet/poles/export", params={**params, "format": "parquet"})
    assert r.status_code == 200
    table = pq.read_table(io.BytesIO(r.content))
    assert table.num_rows == 60
    assert table.column("f_hz").to_pylist() == [p["f_hz"] for p in pages]
    assert table.column("t_ns").to_pylist() == [p["t_ns"] for p in pages]
    capped = api.get("/api/v1/fleet/poles/export", params={**params, "max_rows": 7})
    assert len(list(csv.DictReader(io.StringIO(capped.text)))) == 7
