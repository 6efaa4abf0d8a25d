"""Fleet queries, aggregates and exports, checked against numpy/pyarrow on the rows that were stored."""
from __future__ import annotations

import csv
from datetime import datetime
import io

import numpy as np
import pyarrow.parquet as pq
from sqlalchemy import update

from service.store.times import ns_to_datetime as ns_to_dt
from service.store.models import Machine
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
