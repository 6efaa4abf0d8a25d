"""Order tracking on the API (issue #16), SQLite and PostgreSQL: Bode/polar series of a run, the
1X orbit of a window, runout learned / set / subtracted, roles and the errors that name the problem.

The run goes through the worker's real sink (BatchedSink: windows, poles, order vectors, learned
runout in one transaction): a Jeffcott-like analytic 1X response H(r) = u r^2 / (1 - r^2 + 2 j zeta r)
plus a constant slow-roll runout vector, so every figure has a known answer."""
from __future__ import annotations

import cmath
import math

import numpy as np
import pytest
from sqlalchemy import select

from schemas.wire import Quality, TransientState, WindowHeader
from service.store import models as m
from service.store.partitions import forget_partitions
from service.worker.sinks import BatchedSink, Identified

FS, N = 512.0, 512
T0 = 1_800_000_000_000_000_000
F_CRIT, ZETA, U = 40.0, 0.05, 10e-6          # critical [Hz], damping, unbalance response scale [m]
RUNOUT_X, RUNOUT_Y = 1e-6 * cmath.exp(-1j * math.radians(30)), 0.8e-6 * cmath.exp(-1j * math.radians(120))
SPEEDS = [240.0, 300.0, 360.0, 420.0, 480.0] + list(np.arange(900.0, 4200.0, 150.0))


@pytest.fixture(params=["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)])
def db_url(request, tmp_path):  # overrides the SQLite-only db_url of tests/api/conftest.py
    forget_partitions()
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'pw.db'}"
    return request.getfixturevalue("fresh_pg_database")


def response(rpm: float) -> complex:
    """The analytic 1X unbalance response [m] at ``rpm`` (phase lag grows by 90 deg at the critical)."""
    r = rpm / 60.0 / F_CRIT
    return U * r * r / (1 - r * r + 2j * ZETA * r)


def window(seq: int, rpm: float, rng, quality=(), run_id: str | None = "m1:startup:1") -> Identified:
    t = np.arange(N) / FS
    theta = 2 * np.pi * rpm / 60.0 * t + 0.3
    h = response(rpm)
    x = np.real((h + RUNOUT_X) * np.exp(1j * theta)) + 0.02e-6 * rng.standard_normal(N)
    y = np.real((-1j * h + RUNOUT_Y) * np.exp(1j * theta)) + 0.02e-6 * rng.standard_normal(N)  # y lags x by 90
    header = WindowHeader(site="s1", machine="m1", point="de", seq=seq, t0_ns=T0 + seq * 1_000_000_000, fs=FS, n=N,
                          channels=["x", "y", "angle"], units=["m", "m", "rad"], speed_rpm=rpm,
                          state=TransientState.startup, run_id=run_id, quality=list(quality))
    return Identified(header, [], np.vstack([x, y, np.mod(theta, 2 * np.pi)]).astype(np.float32))


@pytest.fixture
def run(api):
    rng = np.random.default_rng(0)
    items = [window(i, rpm, rng) for i, rpm in enumerate(SPEEDS)]
    items.append(window(len(SPEEDS), 4200.0, rng, quality=[Quality.clipping]))
    sink = BatchedSink(api.sessions)
    sink.store(items[:10])
    sink.store(items[10:])
    with api.sessions() as s:
        run_id = s.scalar(select(m.Run.id))
        machine_id = s.scalar(select(m.Machine.id))
        wids = s.scalars(select(m.Window.id).order_by(m.Window.seq)).all()
    return api, run_id, machine_id, wids


def test_bode_series_is_the_known_response_sorted_by_time(run):
    api, run_id, _, _ = run
    r = api.get(f"/api/v1/runs/{run_id}/bode?channel=x&order=1")
    assert r.status_code == 200, r.text
    body = r.json()
    assert (body["run_id"], body["point"], body["channel"], body["order"], body["compensated"]) == (
        run_id, "de", "x", 1, False)
    pts = body["points"]
    assert len(pts) == len(SPEEDS)  # the clipped window is left out by default
    assert [p["t_ns"] for p in pts] == sorted(p["t_ns"] for p in pts)
    for p in pts:
        h = response(p["speed_rpm"]) + RUNOUT_X
        assert complex(p["re_m"], p["im_m"]) == pytest.approx(h, abs=5 * p["amp_sd_m"] + 1e-9)
        assert p["amp_m"] == pytest.approx(abs(h), abs=5 * p["amp_sd_m"] + 1e-9)
        assert p["phase_deg"] == pytest.approx(math.degrees(-cmath.phase(h)) % 360, abs=1.0)
        assert 0 < p["amp_sd_m"] < 0.01e-6 and p["ok"]
    assert len(api.get(f"/api/v1/runs/{run_id}/bode?ok_only=false").json()["points"]) == len(SPEEDS) + 1
    y = api.get(f"/api/v1/runs/{run_id}/bode?channel=y&point=de").json()["points"]
    assert y[-1]["re_m"] == pytest.approx((-1j * response(y[-1]["speed_rpm"]) + RUNOUT_Y).real, abs=1e-8)


def test_runout_is_learned_from_slow_roll_and_subtracted_only_when_asked(run):
    api, run_id, machine_id, _ = run
    ro = api.get(f"/api/v1/machines/{machine_id}/runout").json()
    assert ro["slow_roll_rpm"] == [200.0, 600.0]
    got = {(i["point"], i["channel"], i["order"]): i for i in ro["items"]}
    assert set(got) == {("de", c, k) for c in "xy" for k in (1, 2)}
    x1 = got[("de", "x", 1)]
    assert (x1["source"], x1["n"]) == ("learned", 5)  # the five windows in 200-600 rpm
    # the mean of the slow-roll vectors: runout plus the (small, known) response at 240-480 rpm
    expect = RUNOUT_X + np.mean([response(s) for s in SPEEDS[:5]])
    assert complex(x1["re_m"], x1["im_m"]) == pytest.approx(expect, abs=0.01e-6)
    assert x1["phase_deg"] == pytest.approx(math.degrees(-cmath.phase(expect)) % 360, abs=1.0)
    comp = api.get(f"/api/v1/runs/{run_id}/bode?compensate=true").json()
    assert comp["compensated"] and comp["runout"]["re_m"] == pytest.approx(x1["re_m"])
    learned = complex(x1["re_m"], x1["im_m"])
    for p in comp["points"]:  # the measured vector less the learned one, at every speed
        want = response(p["speed_rpm"]) + RUNOUT_X - learned
        assert complex(p["re_m"], p["im_m"]) == pytest.approx(want, abs=0.02e-6)
    # the critical: amplitude peaks there and the compensated phase lag is 90 deg
    peak = max(comp["points"], key=lambda p: p["amp_m"])
    assert peak["speed_rpm"] == pytest.approx(F_CRIT * 60, rel=0.04)
    at = min(comp["points"], key=lambda p: abs(p["speed_rpm"] - F_CRIT * 60))
    assert at["phase_deg"] == pytest.approx(90.0, abs=3.0)
    plain = api.get(f"/api/v1/runs/{run_id}/bode").json()
    assert plain["points"][0]["re_m"] != pytest.approx(comp["points"][0]["re_m"])


def test_engineer_sets_runout_viewer_and_operator_get_403(run):
    api, run_id, machine_id, _ = run
    body = {"items": [{"point": "de", "channel": "x", "order": 1, "amp_m": 2e-6, "phase_deg": 45.0}]}
    for role in ("viewer", "operator"):
        r = api.call("PUT", f"/api/v1/machines/{machine_id}/runout", role, json=body)
        assert r.status_code == 403, r.text
    r = api.call("PUT", f"/api/v1/machines/{machine_id}/runout", "engineer", json=body)
    assert r.status_code == 200, r.text
    x1 = next(i for i in r.json()["items"] if (i["channel"], i["order"]) == ("x", 1))
    assert (x1["source"], x1["n"], x1["set_by"]) == ("set", 0, "test-engineer")
    assert (x1["amp_m"], x1["phase_deg"]) == (pytest.approx(2e-6), pytest.approx(45.0))
    comp = api.get(f"/api/v1/runs/{run_id}/bode?compensate=true").json()
    set_vec = 2e-6 * cmath.exp(-1j * math.radians(45))
    p = comp["points"][-1]
    assert complex(p["re_m"], p["im_m"]) == pytest.approx(response(p["speed_rpm"]) + RUNOUT_X - set_vec, abs=0.02e-6)
    # handing it back to learning drops the set vector
    r = api.call("PUT", f"/api/v1/machines/{machine_id}/runout", "engineer",
                 json={"items": [{"point": "de", "channel": "x", "order": 1, "learn": True}]})
    assert ("x", 1) not in {(i["channel"], i["order"]) for i in r.json()["items"]}


def test_orbit_is_the_1x_ellipse_over_one_turn(run):
    api, _, _, wids = run
    wid = wids[len(SPEEDS) - 1]
    r = api.get(f"/api/v1/windows/{wid}/orbit?order=1")
    assert r.status_code == 200, r.text
    o = r.json()
    assert len(o["x_m"]) == len(o["y_m"]) == 64 and o["key_index"] == 0 and not o["compensated"]
    h = response(o["speed_rpm"])
    th = 2 * np.pi * np.arange(64) / 64
    assert np.allclose(o["x_m"], np.real((h + RUNOUT_X) * np.exp(1j * th)), atol=0.02e-6)
    assert np.allclose(o["y_m"], np.real((-1j * h + RUNOUT_Y) * np.exp(1j * th)), atol=0.02e-6)
    comp = api.get(f"/api/v1/windows/{wid}/orbit?compensate=true").json()
    # y = Re(-j h e^{j th}) lags x by 90 deg: a circle of radius |h| once the runout is out (forward whirl)
    rad = np.hypot(comp["x_m"], comp["y_m"])
    assert comp["compensated"] and np.allclose(rad, abs(h), rtol=0.05)
    assert len(api.get(f"/api/v1/windows/{wid}/orbit?order=2").json()["x_m"]) == 64


def test_bad_input_names_the_problem(run):
    api, run_id, machine_id, wids = run
    cases = [
        (f"/api/v1/runs/{run_id + 99}/bode", 404, f"run {run_id + 99} not found"),
        (f"/api/v1/runs/{run_id}/bode?point=nde", 404, "no order vectors at point 'nde' (its points: de)"),
        (f"/api/v1/runs/{run_id}/bode?order=3", 422, "order"),
        (f"/api/v1/runs/{run_id}/bode?channel=z", 422, "channel"),
        (f"/api/v1/windows/{wids[-1] + 99}/orbit", 404, "not found"),
        (f"/api/v1/machines/{machine_id + 99}/runout", 404, f"machine {machine_id + 99} not found"),
        ("/api/v1/runs/0/bode", 422, "run_id"),
    ]
    for path, code, text in cases:
        r = api.get(path)
        assert r.status_code == code, (path, r.text)
        assert text in r.text, (path, r.text)
    put = f"/api/v1/machines/{machine_id}/runout"
    for body, text in [
        ({"items": [{"point": "nde", "amp_m": 1e-6, "phase_deg": 0}]}, "has no point 'nde'"),
        ({"items": [{"point": "de", "amp_m": 1e-6}]}, "amp_m and phase_deg are both required"),
        ({"items": [{"point": "de", "amp_m": 1e-6, "phase_deg": 0, "learn": True}]}, "not both"),
        ({"items": [{"point": "de", "amp_m": -1e-6, "phase_deg": 0}]}, "amp_m"),
        ({"items": []}, "items"),
    ]:
        r = api.call("PUT", put, "engineer", json=body)
        assert r.status_code == 422 and text in r.text, r.text


def test_openapi_describes_the_order_routes(api):
    spec = api.client.get("/openapi.json").json()
    for path in ("/api/v1/runs/{run_id}/bode", "/api/v1/windows/{window_id}/orbit", "/api/v1/machines/{machine_id}/runout"):
        assert path in spec["paths"]
    assert "phase lag" in next(t for t in spec["tags"] if t["name"] == "orders")["description"]
    assert spec["paths"]["/api/v1/machines/{machine_id}/runout"]["put"]["responses"]["403"]
