"""Machines, compact state, ETag/304 and the `since` cursor, against a store filled by save_window."""
from __future__ import annotations

from datetime import datetime, timedelta

from schemas.wire import Quality
from tests.api.conftest import store_window


def _fill(sessions):
    with sessions() as s:
        for seq in range(3):
            store_window(s, "plant", "pump1", "de", seq, poles={"x": [(1, 30.0 + seq, 0.05), (2, 80.0, 0.02)]})
        store_window(s, "plant", "pump1", "nde", 0, poles={"y": [(1, 31.0, 0.04)]}, quality=[Quality.clipping])
        store_window(s, "other", "fan1", "p", 0, poles={})


def test_healthz_needs_no_token(api):
    r = api.client.get("/healthz")
    assert r.status_code == 200
    body = r.json()
    assert body["database"] == "ok" and body["zenoh"] == "off" and body["status"] == "ok"


def test_list_and_get_machines(api):
    _fill(api.sessions)
    r = api.get("/api/v1/machines")
    assert r.status_code == 200
    items = r.json()["items"]
    assert [(m["site"], m["name"]) for m in items] == [("other", "fan1"), ("plant", "pump1")]
    pump = items[1]
    assert pump["points"] == ["de", "nde"]
    assert api.get("/api/v1/machines", params={"site": "plant"}).json()["items"][0]["name"] == "pump1"
    one = api.get(f"/api/v1/machines/{pump['id']}")
    assert one.status_code == 200 and one.json()["name"] == "pump1"
    pts = api.get(f"/api/v1/machines/{pump['id']}/points").json()
    assert [p["name"] for p in pts] == ["de", "nde"]
    assert api.get("/api/v1/machines/999999").status_code == 404


def test_state_latest_modes_and_quality(api):
    _fill(api.sessions)
    pump = next(m for m in api.get("/api/v1/machines").json()["items"] if m["name"] == "pump1")
    st = api.get(f"/api/v1/machines/{pump['id']}/state").json()
    # latest f per (point, channel, mode): de/x mode 1 is the seq-2 window (32 Hz)
    modes = {(m["point"], m["channel"], m["mode"]): m for m in st["modes"]}
    assert modes[("de", "x", 1)]["f_hz"] == 32.0
    assert modes[("de", "x", 2)]["zeta"] == 0.02
    assert modes[("nde", "y", 1)]["f_hz"] == 31.0
    assert st["status"] == "not_ok" and st["quality"] == ["clipping"]
    assert st["worst_alarm"] is None and st["active_alarms"] == 0
    points = {p["point"]: p for p in st["points"]}
    assert points["de"]["seq"] == 2 and points["nde"]["ok"] is False
    assert datetime.fromisoformat(st["last_update"]) == datetime.fromisoformat(points["de"]["t"])
    assert st["present"] is None  # Zenoh off in this app


def test_etag_304_changes_with_content(api):
    _fill(api.sessions)
    r1 = api.get("/api/v1/state")
    tag = r1.headers["etag"]
    r2 = api.get("/api/v1/state", headers={"If-None-Match": tag})
    assert r2.status_code == 304 and r2.content == b""
    m1 = api.get("/api/v1/machines")
    assert api.get("/api/v1/machines", headers={"If-None-Match": m1.headers["etag"]}).status_code == 304
    with api.sessions() as s:
        store_window(s, "plant", "pump2", "de", 0, poles={})
    m2 = api.get("/api/v1/machines", headers={"If-None-Match": m1.headers["etag"]})
    assert m2.status_code == 200 and m2.headers["etag"] != m1.headers["etag"]


def test_since_cursor_returns_only_updated_machines(api):
    _fill(api.sessions)
    first = api.get("/api/v1/state").json()
    assert {m["machine"] for m in first["items"]} == {"pump1", "fan1"}
    # pump1's data ends at T0 + 3 s; ask for changes after T0 + 2.5 s
    since = datetime.fromisoformat(first["items"][1]["last_update"]) - timedelta(milliseconds=500)
    later = api.get("/api/v1/state", params={"since": since.isoformat()}).json()
    assert [m["machine"] for m in later["items"]] == ["pump1"]
    assert later["cursor"] == first["items"][1]["last_update"] == first["cursor"]
    assert api.get("/api/v1/state", params={"since": later["cursor"]}).json()["items"] == []
    with api.sessions() as s:
        store_window(s, "other", "fan1", "p", 10, poles={})  # ends at T0 + 11 s
    later = api.get("/api/v1/state", params={"since": since.isoformat()}).json()
    assert {m["machine"] for m in later["items"]} == {"pump1", "fan1"}
