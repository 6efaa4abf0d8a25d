"""The dashboard in headless Chromium against the real API and a seeded store.

Screenshots go to test-artifacts/dashboard/. Marked ``browser``: skipped with the reason when
/usr/bin/chromium or Python playwright is missing.
"""
from __future__ import annotations

from datetime import UTC, datetime

import httpx
import numpy as np
import pytest

from schemas.wire import TransientState
from tests.dashboard.conftest import shot
from tests.dashboard.seed import REGION, make_pole, save

pytestmark = [pytest.mark.browser, pytest.mark.timeout(180)]

TRACES_JS = """(id) => document.getElementById(id).data.map(t => ({
    kind: t.meta ? t.meta.kind : null, channel: t.meta ? t.meta.channel : null,
    sigma: t.meta ? t.meta.sigma : null, x: Array.from(t.x), y: Array.from(t.y)}))"""


def _get(server, token, path):
    r = httpx.get(server + "/api/v1" + path, headers={"Authorization": f"Bearer {token}"}, timeout=10)
    r.raise_for_status()
    return r.json()


def _machine_id(server, token, name):
    return next(m["id"] for m in _get(server, token, "/machines")["items"] if m["name"] == name)


def _segments(xs, ys):
    """Split a null-separated Plotly line trace into (n, 2) arrays."""
    segs, cur = [], []
    for x, y in zip(xs, ys):
        if x is None or y is None:
            if cur:
                segs.append(np.array(cur, float))
            cur = []
        else:
            cur.append((x, y))
    if cur:
        segs.append(np.array(cur, float))
    return segs


def _mahalanobis2(pts, mean, cov):
    d = pts - np.asarray(mean, float)
    return np.einsum("ni,ij,nj->n", d, np.linalg.inv(np.asarray(cov, float)), d)


def test_fleet_page_lists_seeded_machines(page_for, store):
    page = page_for("viewer")
    rows = page.locator("#fleet tbody tr.machine-row")
    assert rows.count() == 2
    text = page.inner_text("#fleet")
    assert "site-a / pump-1" in text and "site-a / fan-2" in text
    # latest modes come from the store: pump-1's newest x pole is the last r2 pole
    last_x = [p for ch, p in store["written"]["pump-1"]["r2"] if ch == "x"][-1]
    assert f"x:{last_x.f_hz:.2f} Hz" in text
    assert not page.errors, page.errors
    shot(page, "fleet")


@pytest.mark.parametrize("plane", ["fz", "z"])
def test_pole_map_draws_seeded_points_and_3_sigma_ellipses(page_for, server, tokens, store, plane):
    page = page_for("viewer")
    mid = _machine_id(server, tokens["viewer"], "pump-1")
    page.goto(f"{server}/#/machine/{mid}")
    div = f"polemap-{plane}"
    page.wait_for_function(f"() => document.getElementById('{div}').data && "
                           f"document.getElementById('{div}').data.some(t => t.meta && t.meta.kind === 'ellipses')",
                           timeout=10_000)
    traces = page.evaluate(TRACES_JS, div)
    written = store["written"]["pump-1"]

    def coords(p):
        return (p.f_hz, p.zeta) if plane == "fz" else (p.re, p.im)

    cov_key = "cov_fz" if plane == "fz" else "cov_z"
    # the first run is the reference cloud (points only), the later run is drawn with ellipses
    ref = next(t for t in traces if t["kind"] == "reference")
    np.testing.assert_allclose(sorted(zip(ref["x"], ref["y"])), sorted(coords(p) for _, p in written["r1"]), rtol=1e-12)
    for ch in ("x", "y"):
        seeded = [p for c, p in written["r2"] if c == ch]
        pts = next(t for t in traces if t["kind"] == "poles" and t["channel"] == ch)
        np.testing.assert_allclose(np.c_[pts["x"], pts["y"]], [coords(p) for p in seeded], rtol=1e-12)
        ell = next(t for t in traces if t["kind"] == "ellipses" and t["channel"] == ch)
        assert ell["sigma"] == 3
        segs = _segments(ell["x"], ell["y"])
        assert len(segs) == len(seeded)
        for seg, p in zip(segs, seeded):
            # every boundary point sits at Mahalanobis distance 3 of that pole's own covariance
            d2 = _mahalanobis2(seg, coords(p), getattr(p, cov_key))
            np.testing.assert_allclose(d2, 9.0, rtol=1e-6)
    if plane == "fz":
        # the machine's reference class at 3 sigma of its own covariance, and the rule's region
        rc = store["written"]["class"]
        (cls,) = [t for t in traces if t["kind"] == "class"]
        pts = np.c_[cls["x"], cls["y"]]
        np.testing.assert_allclose(_mahalanobis2(pts, rc.mean, rc.cov), 9.0, rtol=1e-6)
        (reg,) = [t for t in traces if t["kind"] == "region"]
        c, (a, b), th = REGION["center"], REGION["axes"], REGION["angle_rad"]
        d = np.c_[reg["x"], reg["y"]] - c
        u = d[:, 0] * np.cos(th) + d[:, 1] * np.sin(th)
        v = -d[:, 0] * np.sin(th) + d[:, 1] * np.cos(th)
        np.testing.assert_allclose((u / a) ** 2 + (v / b) ** 2, 1.0, rtol=1e-9)
    # and Plotly rendered them into the SVG
    assert page.locator(f"#{div} .scatterlayer .trace").count() >= len(traces) - 1
    assert not page.errors, page.errors
    shot(page, f"machine-polemap-{plane}")


def _raise_alarm(server, tokens, store) -> int:
    """Rule through the API (engineer), then a window whose pole breaks it, stored and evaluated the
    way the worker does; returns the alarm id."""
    from schemas.poles import PoleFrame
    from service.alarms import evaluate

    mid = _machine_id(server, tokens["viewer"], "pump-1")
    r = httpx.post(server + "/api/v1/rules", headers={"Authorization": f"Bearer {tokens['engineer']}"}, timeout=10,
                   json={"name": "damping floor", "machine_id": mid, "spec": {"kind": "damping_floor", "alert": 0.02}})
    assert r.status_code == 201, r.text
    seq = store["written"]["next_seq"]
    low = make_pole(40.5, 0.008, np.diag([0.04, 1e-6]))
    with store["sessions"]() as s:
        save(s, "pump-1", seq, "pump-1-r2", TransientState.startup, 5000.0, {"x": [low]})
        from sqlalchemy import select

        from service.store import models as m

        w = s.scalars(select(m.Window).where(m.Window.seq == seq)).first()
        frame = PoleFrame(site="site-a", machine="pump-1", point="brg-right", channel="x", seq=seq, t0_ns=w.t0_ns,
                          t1_ns=w.t1_ns, speed_rpm=5000.0, state=TransientState.startup, order=2, poles=[low])
        events = evaluate(s, [frame], now=datetime.now(UTC))
        s.commit()
    mine = [e for e in events if e.rule_id == r.json()["id"]]
    assert mine, f"the damping-floor rule did not fire: {events}"
    return mine[-1].alarm_id


def test_alarm_appears_on_open_page_without_reload(page_for, server, tokens, store):
    page = page_for("operator")
    page.wait_for_function("() => document.getElementById('live').classList.contains('on')", timeout=10_000)
    assert page.locator("#fleet-alarms tr.alarm-row").count() == 0
    page.evaluate("() => { window.__noReload = 42; }")
    alarm_id = _raise_alarm(server, tokens, store)
    # the acceptance bound: on the open page within 2 s of the commit, without reload
    page.wait_for_selector(f"#fleet-alarms tr.alarm-row[data-alarm-id='{alarm_id}']", timeout=2000)
    store["alarm_id"] = alarm_id
    assert page.evaluate("() => window.__noReload") == 42  # same document: no reload happened
    assert "damping floor" in page.inner_text("#fleet-alarms")
    # the event itself is logged on the page as it arrives
    page.wait_for_selector(f"#events tr.event-row[data-alarm-id='{alarm_id}']", timeout=2000)
    shot(page, "alarm-live")


def test_viewer_sees_the_alarm_but_no_acknowledge_button(page_for, server, tokens, store):
    alarm_id = store.get("alarm_id") or _raise_alarm(server, tokens, store)
    store["alarm_id"] = alarm_id
    page = page_for("viewer")
    page.wait_for_selector(f"#fleet-alarms tr.alarm-row[data-alarm-id='{alarm_id}']", timeout=5000)
    assert page.locator(f"#fleet-alarms tr.alarm-row[data-alarm-id='{alarm_id}']").get_attribute("data-state") == "unack"
    assert page.locator(".ack-btn").count() == 0
    assert page.locator(".shelve-btn").count() == 0
    shot(page, "alarm-viewer")
    r = httpx.post(f"{server}/api/v1/alarms/{alarm_id}/ack", headers={"Authorization": f"Bearer {tokens['viewer']}"}, json={})
    assert r.status_code == 403  # and the API refuses it anyway


def test_operator_acknowledges_with_the_button(page_for, server, tokens, store):
    alarm_id = store.get("alarm_id") or _raise_alarm(server, tokens, store)
    page = page_for("operator")
    btn = page.locator(f"#fleet-alarms tr.alarm-row[data-alarm-id='{alarm_id}'] .ack-btn")
    btn.wait_for(timeout=5000)
    shot(page, "alarm-operator-before-ack")
    btn.click()
    page.wait_for_selector(f"#fleet-alarms tr.alarm-row[data-alarm-id='{alarm_id}'][data-state='ack']", timeout=5000)
    assert page.locator(f"#fleet-alarms tr.alarm-row[data-alarm-id='{alarm_id}'] .ack-btn").count() == 0
    a = _get(server, tokens["viewer"], f"/alarms/{alarm_id}")
    assert a["state"] == "ack" and a["acked_by"] == "operator-user"
    shot(page, "alarm-operator-acked")


def test_operator_shelves_with_the_button(page_for, server, tokens, store):
    alarm_id = store.get("alarm_id") or _raise_alarm(server, tokens, store)
    page = page_for("operator")
    row = f"#fleet-alarms tr.alarm-row[data-alarm-id='{alarm_id}']"
    page.wait_for_selector(f"{row} .shelve-btn", timeout=5000)
    page.select_option(f"{row} select.shelve-for", "3600")
    page.click(f"{row} .shelve-btn")
    page.wait_for_selector(row, state="detached", timeout=5000)  # shelved alarms leave the active list
    a = _get(server, tokens["viewer"], f"/alarms/{alarm_id}")
    assert a["state"] == "shelved"
    from datetime import datetime as dt

    left = (dt.fromisoformat(a["shelved_until"].replace("Z", "+00:00")) - datetime.now(UTC)).total_seconds()
    assert 3500 < left <= 3600
    shot(page, "alarm-operator-shelved")
