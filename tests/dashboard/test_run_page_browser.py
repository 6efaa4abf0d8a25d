"""The run page in headless Chromium against the real API: measured vs model Bode, polar and poles
vs speed, the named cause with its gain, the report, the 1X orbit; the machine page's runs and model
control (viewers cannot change the model: disabled control and a 403 from the API); the fleet's last
diagnosis. Data from tests/dashboard/seed_runs.py (known answers); screenshots in
test-artifacts/dashboard/."""
from __future__ import annotations

import httpx
import numpy as np
import pytest

from tests.dashboard.conftest import shot

pytestmark = [pytest.mark.browser, pytest.mark.timeout(180)]

TRACES_JS = """(id) => document.getElementById(id).data.map(t => ({
    meta: t.meta || {}, name: t.name || '', yaxis: t.yaxis || 'y',
    x: Array.from(t.x || []), y: Array.from(t.y || [])}))"""


SECOND_MODE_HZ = 120.0


@pytest.fixture(scope="module", autouse=True)
def more_poles(store):
    """A second, higher tracked mode (tracking id 0, as the worker numbers its first track) and a 1X
    harmonic pole in every window of pump-1-r2's x channel: the run page must keep them out of the
    first-mode trace (lowest f per window and channel; harmonics never)."""
    from sqlalchemy import select

    from service.store import models as m
    from tests.dashboard.seed import make_pole

    with store["sessions"]() as s:
        ws = s.scalars(select(m.Window).where(m.Window.run_id == store["written"]["runs"]["r2"])).all()
        rows = []
        for w in ws:
            for p in (make_pole(SECOND_MODE_HZ, 0.02, np.diag([0.04, 1e-6]), mode=0),
                      make_pole(w.speed_rpm / 60, 0.001, np.diag([0.01, 1e-8]), mode=5).model_copy(update={"harmonic": 1})):
                rows.append(dict(window_id=w.id, machine_id=store["written"]["runs"]["machine_id"], point_id=w.point_id,
                                 t_ns=w.t0_ns, speed_rpm=w.speed_rpm, ok=True, channel="x", mode=p.mode, f_hz=p.f_hz,
                                 zeta=p.zeta, re=p.re, im=p.im, f_sd=p.f_sd, zeta_sd=p.zeta_sd, harmonic=p.harmonic,
                                 cov_z_rr=p.cov_z[0][0], cov_z_ri=p.cov_z[0][1], cov_z_ii=p.cov_z[1][1],
                                 cov_fz_ff=p.cov_fz[0][0], cov_fz_fz=p.cov_fz[0][1], cov_fz_zz=p.cov_fz[1][1]))
        s.execute(m.Pole.__table__.insert(), rows)
        s.commit()
    return len(ws)


def _h(token):
    return {"Authorization": f"Bearer {token}"}


def _traces(page, div, kind, quantity, **meta):
    out = [t for t in page.evaluate(TRACES_JS, div) if t["meta"].get("kind") == kind and t["meta"].get("quantity") == quantity
           and all(t["meta"].get(k) == v for k, v in meta.items())]
    return out


def _one(page, div, kind, quantity, **meta):
    ts = _traces(page, div, kind, quantity, **meta)
    assert len(ts) == 1, (div, kind, quantity, meta, [t["meta"] for t in page.evaluate(TRACES_JS, div)])
    return ts[0]


def _same_angle(got, want):
    """Equal as phases [deg] (the page unwraps them along speed), and continuous: no 360 jumps."""
    got = np.array(got, float)
    np.testing.assert_allclose((got - np.array(want, float) + 180) % 360 - 180, 0, atol=1e-6)
    assert np.all(np.abs(np.diff(got)) <= 180)
    assert 0 <= got[~np.isnan(got)][-1] < 360  # the branch is set at top speed, for every series alike


def _um(values):
    return [None if v is None else v * 1e6 for v in values]


def _open_run(page, server, run_id):
    page.goto(f"{server}/#/run/{run_id}")
    page.wait_for_selector(f"#run-view[data-loaded='{run_id}']", state="attached", timeout=15_000)


def test_run_page_bode_measured_vs_model(page_for, server, store):
    runs = store["written"]["runs"]
    curves = runs["body"]["curves"]
    page = page_for("viewer")
    _open_run(page, server, runs["r2"])
    for ch in ("x", "y"):
        seeded = [o for o in runs["orders"] if o["channel"] == ch]  # in time order
        amp = _one(page, "run-bode", "measured", "amp", channel=ch)
        np.testing.assert_allclose(amp["x"], [o["speed_rpm"] for o in seeded])
        np.testing.assert_allclose(amp["y"], [o["amp_m"] * 1e6 for o in seeded], rtol=1e-9)  # [um]
        phase = _one(page, "run-bode", "measured", "phase", channel=ch)
        _same_angle(phase["y"], [o["phase_deg"] for o in seeded])
        polar = _one(page, "run-polar", "measured", "polar", channel=ch)
        a = np.array([o["amp_m"] for o in seeded]) * 1e6
        ph = np.radians(phase["y"])
        np.testing.assert_allclose(np.c_[polar["x"], polar["y"]], np.c_[a * np.cos(ph), a * np.sin(ph)], rtol=1e-9, atol=1e-12)
    for side in ("model", "candidate"):
        for ch, sfx in (("x", ""), ("y", "_y")):
            amp = _one(page, "run-bode", side, "amp", channel=ch)
            np.testing.assert_allclose(amp["x"], curves["speed_rpm"])
            np.testing.assert_allclose(amp["y"], _um(curves[side][f"amp_1x{sfx}_m"]), rtol=1e-12)
            phase = _one(page, "run-bode", side, "phase", channel=ch)
            _same_angle(phase["y"], curves[side][f"phase_1x{sfx}_deg"])
            assert phase["yaxis"] == "y2"
            _one(page, "run-polar", side, "polar", channel=ch)
    # what the page shows is what the seed means: the named cause's curve follows the measurement
    # (f0 40.5 vs 40 Hz) better than the calibrated model (44 Hz), as a diagnosis that names it says
    meas = _one(page, "run-bode", "measured", "amp", channel="x")

    def misfit(side):
        t = _one(page, "run-bode", side, "amp", channel="x")
        return np.abs(np.log(np.array(meas["y"]) / np.interp(meas["x"], t["x"], t["y"]))).sum()

    assert misfit("candidate") < 0.5 * misfit("model")
    axes = page.evaluate("() => { const l = document.getElementById('run-bode').layout;"
                         " return [l.xaxis.title.text, l.yaxis.title.text, l.yaxis2.title.text]; }")
    assert axes == ["running speed [rpm]", "1X amplitude [µm]", "1X phase [deg]"]
    assert page.locator("#run-bode .scatterlayer .trace").count() >= 6  # Plotly drew them
    assert not page.errors, page.errors
    shot(page, "run-page")


def test_run_page_poles_vs_speed_measured_vs_model(page_for, server, store, more_poles):
    runs = store["written"]["runs"]
    curves = runs["body"]["curves"]
    page = page_for("viewer")
    _open_run(page, server, runs["r2"])
    for ch in ("x", "y"):
        seeded = [p for c, p in store["written"]["pump-1"]["r2"] if c == ch]
        f = _one(page, "run-poles", "measured", "f", channel=ch)
        np.testing.assert_allclose(f["y"], [p.f_hz for p in seeded], rtol=1e-12)  # only this run's poles
        np.testing.assert_allclose(f["x"], [1000.0 + 800.0 * i for i in range(6)])
        z = _one(page, "run-poles", "measured", "zeta", channel=ch)
        np.testing.assert_allclose(z["y"], [p.zeta for p in seeded], rtol=1e-12)
    other = _one(page, "run-poles", "other", "f")  # the second mode, apart; the 1X harmonic nowhere
    assert other["y"] == [SECOND_MODE_HZ] * more_poles
    for side in ("model", "candidate"):
        for ch, sfx in (("x", ""), ("y", "_y")):
            f = _one(page, "run-poles", side, "f", channel=ch)
            np.testing.assert_allclose(f["x"], curves["speed_rpm"])
            np.testing.assert_allclose(f["y"], curves[side][f"f1{sfx}_hz"], rtol=1e-12)
            z = _one(page, "run-poles", side, "zeta", channel=ch)
            np.testing.assert_allclose(z["y"], curves[side][f"zeta1{sfx}"], rtol=1e-12)
    bands = _one(page, "run-poles", "bands", "f", channel="x")
    assert bands["y"][3] is None  # the band without an estimate is a gap, not a zero
    assert page.evaluate("() => document.getElementById('run-poles').layout.yaxis.title.text") == "natural frequency f [Hz]"
    assert not page.errors, page.errors


def test_run_page_names_the_cause_with_gain_explanation_and_report(page_for, server, store):
    runs = store["written"]["runs"]
    body = runs["body"]
    page = page_for("viewer")
    _open_run(page, server, runs["r2"])
    assert page.get_attribute("#run-cause", "data-cause") == body["cause"] == "preload"
    assert page.inner_text("#run-cause .badge.cause") == "preload"
    assert page.inner_text("#run-gain") == f"{body['gain']:.2f}"
    assert page.inner_text("#run-explanation") == body["explanation"]
    cands = page.locator("#run-candidates tbody tr")
    assert cands.count() == len(body["candidates"])
    gains = [float(cands.nth(i).locator("td").nth(4).inner_text()) for i in range(cands.count())]
    assert gains == sorted(gains, reverse=True)
    assert page.locator("#run-candidates tr.chosen").get_attribute("data-cause") == "preload"
    assert "stiffness_scale" in page.inner_text("#run-calibration")
    assert page.locator("#run-fit-residuals tbody tr").count() == len(body["info"]["fit"]["residuals"])
    assert page.locator("#run-residuals tbody tr").count() == len(body["residuals_nominal"]["families"])
    shot(page, "run-page-report")
    assert not page.errors, page.errors


def test_run_page_orbit_is_1x_filtered_at_the_resonance(page_for, server, store):
    runs = store["written"]["runs"]
    page = page_for("viewer")
    _open_run(page, server, runs["r2"])
    # 1X orbit of the window nearest the measured resonance (64 points over one turn, closed)
    page.wait_for_function("() => { const d = document.getElementById('run-orbit').data; return d && d.length; }", timeout=10_000)
    orbit = _one(page, "run-orbit", "orbit", None)
    peak = max((o for o in runs["orders"] if o["channel"] == "x"), key=lambda o: o["amp_m"])
    assert page.input_value("#run-orbit-window") == str(peak["window_id"])
    assert len(orbit["x"]) == 65 and orbit["x"][0] == orbit["x"][-1]
    r_x = (max(orbit["x"]) - min(orbit["x"])) / 2  # [um]: the x 1X amplitude of that window
    assert r_x == pytest.approx(peak["amp_m"] * 1e6, rel=0.02)
    assert not page.errors, page.errors


def test_machine_page_lists_runs_with_diagnosis_and_links_to_the_run(page_for, server, store):
    runs = store["written"]["runs"]
    page = page_for("viewer")
    page.goto(f"{server}/#/machine/{runs['machine_id']}")
    r2 = page.locator(f"#machine-runs tr.run-row[data-run-id='{runs['r2']}']")
    r2.wait_for(timeout=10_000)
    assert r2.get_attribute("data-status") == "done" and r2.get_attribute("data-cause") == "preload"
    text = r2.inner_text()
    assert "startup" in text and "1000 – 5000" in text and "0.62" in text
    r1 = page.locator(f"#machine-runs tr.run-row[data-run-id='{runs['r1']}']")
    assert r1.get_attribute("data-status") == "queued" and r1.get_attribute("data-cause") == ""
    shot(page, "machine-runs")
    r2.locator("a").first.click()
    page.wait_for_function("() => document.getElementById('run-cause').dataset.cause === 'preload'", timeout=10_000)
    assert not page.errors, page.errors


def test_fleet_shows_each_machines_last_diagnosis(page_for, store):
    page = page_for("viewer")
    page.wait_for_selector("#fleet td.last-diagnosis[data-cause='preload']", timeout=10_000)
    row = page.locator("#fleet tr.machine-row", has_text="pump-1")
    assert row.locator("td.last-diagnosis").get_attribute("data-run-id") == str(store["written"]["runs"]["r2"])
    assert "gain 0.62" in row.inner_text()
    fan = page.locator("#fleet tr.machine-row", has_text="fan-2")
    assert fan.locator("td.last-diagnosis").get_attribute("data-run-id") == str(store["written"]["runs"]["fan_run"])
    shot(page, "fleet-diagnoses")


def test_viewer_cannot_change_a_machines_model(page_for, server, tokens, store):
    mid = store["written"]["runs"]["machine_id"]
    page = page_for("viewer")
    page.goto(f"{server}/#/machine/{mid}")
    page.wait_for_function("() => document.getElementById('model-current').dataset.rig === 'seed-a'", timeout=10_000)
    assert "rig seed-a version 1" in page.inner_text("#model-current")
    for sel in ("#model-save", "#model-rig", "#model-comment"):
        assert page.is_disabled(sel), sel
    assert "only an engineer" in page.inner_text("#model-hint")
    shot(page, "model-viewer")
    for role in ("viewer", "operator"):
        r = httpx.put(f"{server}/api/v1/machines/{mid}/model", headers=_h(tokens[role]), json={"rig": "seed-b"}, timeout=10)
        assert r.status_code == 403, (role, r.text)
    got = httpx.get(f"{server}/api/v1/machines/{mid}/model", headers=_h(tokens["viewer"]), timeout=10).json()
    assert (got["rig"], got["version"]) == ("seed-a", 1)  # unchanged


def test_engineer_changes_the_model_with_the_control(page_for, server, tokens, store):
    mid = store["written"]["runs"]["machine_id"]
    page = page_for("engineer")
    page.goto(f"{server}/#/machine/{mid}")
    page.wait_for_function("() => document.getElementById('model-current').dataset.rig === 'seed-a'", timeout=10_000)
    assert not page.is_disabled("#model-save")
    # a rig TOML the API refuses: the page says why and nothing changes
    page.select_option("#model-rig", "toml")
    page.fill("#model-toml", "this is not a rig")
    page.click("#model-save")
    page.wait_for_function("() => document.getElementById('model-error').textContent.includes('model not changed')",
                           timeout=10_000)
    assert httpx.get(f"{server}/api/v1/machines/{mid}/model", headers=_h(tokens["viewer"]), timeout=10).json()["version"] == 1
    page.select_option("#model-rig", "seed-b")
    page.fill("#model-comment", "rebuilt bearing housing")
    page.click("#model-save")
    page.wait_for_function("() => document.getElementById('model-current').dataset.rig === 'seed-b'", timeout=10_000)
    got = httpx.get(f"{server}/api/v1/machines/{mid}/model", headers=_h(tokens["viewer"]), timeout=10).json()
    assert (got["rig"], got["version"], got["created_by"]) == ("seed-b", 2, "engineer-user")
    assert got["comment"] == "rebuilt bearing housing"
    assert page.get_attribute("#model-current", "data-version") == "2"
    shot(page, "model-engineer")
    assert not page.errors, page.errors


def test_run_page_of_an_undiagnosed_run_says_why_and_still_shows_its_poles(page_for, server, store):
    runs = store["written"]["runs"]
    page = page_for("viewer")
    _open_run(page, server, runs["r1"])
    assert page.get_attribute("#run-cause", "data-cause") == ""
    assert "queued" in page.inner_text("#run-cause")  # the job's status, from the API's 404 detail
    seeded = [p for c, p in store["written"]["pump-1"]["r1"] if c == "x"]
    f = _one(page, "run-poles", "measured", "f", channel="x")
    np.testing.assert_allclose(f["y"], [p.f_hz for p in seeded], rtol=1e-12)  # r1's poles, not r2's
    assert not _traces(page, "run-poles", "model", "f", channel="x")
    assert not _traces(page, "run-bode", "measured", "amp", channel="x")  # r1 has no 1X vectors
    assert "no measured 1X vectors" in page.inner_text("#run-bode-note")
    assert not page.errors, page.errors


def test_run_page_draws_the_body_the_diagnoser_writes(page_for, server, store):
    """fan-2's report body is service.jobs.body.report_body of a real diagnosis (27 bands, nulls)."""
    runs = store["written"]["runs"]
    body = runs["fan_body"]
    curves = body["curves"]
    page = page_for("viewer")
    _open_run(page, server, runs["fan_run"])
    assert page.get_attribute("#run-cause", "data-cause") == body["cause"]
    for side in ("measured", "model", "candidate"):
        kind = "bands" if side == "measured" else side
        for ch, sfx in (("x", ""), ("y", "_y")):
            f = _one(page, "run-poles", kind, "f", channel=ch)
            assert f["y"] == curves[side][f"f1{sfx}_hz"]  # nulls stay gaps
            if side != "measured":
                amp = _one(page, "run-bode", side, "amp", channel=ch)
                np.testing.assert_allclose(amp["y"], _um(curves[side][f"amp_1x{sfx}_m"]), rtol=1e-12)
                phase = _one(page, "run-bode", side, "phase", channel=ch)
                _same_angle(phase["y"], curves[side][f"phase_1x{sfx}_deg"])  # real lags do wrap through 360
    assert None in curves["measured"]["f1_hz"]
    assert page.locator("#run-candidates tbody tr").count() == len(body["candidates"])
    shot(page, "run-page-real-body")
    assert not page.errors, page.errors
