"""Input checks of `polewatch diagnose` and its record loader: units, NaN gaps, time base, length."""
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from polewatch.cli import app
from polewatch.commands.diagnose import load_record
from service.diagnosis.checks import UNITS, check_amplitude, check_time
from service.diagnosis.diagnose import DELTA_MIN, GAIN_MIN, MIN_BANDS, diagnose_record, prepare_record, thresholds
from service.diagnosis.hidden import draw_case, measure

REC = measure(draw_case(101, "none", duration=60.0))  # healthy 60 s startup, x/y rms ~10 um


def _save(tmp_path, rec, scale=1.0, name="run.npz"):
    f = tmp_path / name
    np.savez(f, t=rec["t"], x=rec["x"] * scale, y=rec["y"] * scale, key=rec["key"])
    return f


@pytest.mark.parametrize("units", sorted(UNITS))
def test_loader_converts_every_unit_to_metres(tmp_path, units):
    f = _save(tmp_path, REC, 1.0 / UNITS[units])
    rec = load_record(f, units)
    np.testing.assert_allclose(rec["x"], REC["x"], rtol=1e-12)
    np.testing.assert_allclose(rec["y"], REC["y"], rtol=1e-12)


def test_amplitude_that_contradicts_the_units_is_refused_by_the_cli(tmp_path):
    # the record is in um (rms ~10) but declared as metres: 10 m of shaft motion
    f = _save(tmp_path, REC, 1e6)
    r = CliRunner().invoke(app, ["diagnose", "--measured", str(f), "--units", "m", "--json", str(tmp_path / "o.json")])
    assert r.exit_code == 2
    out = r.output.replace("\n", " ")
    seen = np.sqrt(np.mean((REC["x"] * 1e6 - np.median(REC["x"] * 1e6)) ** 2))
    assert "--units m" in out and "rms" in out and f"{seen:.3g} m" in out, out
    assert "um" in out  # the hint names the units under which it would be plausible
    assert not (tmp_path / "o.json").exists()


def test_amplitude_check_bounds():
    x = 1e-5 * np.sin(np.arange(1000) * 0.3)
    check_amplitude(x, x, "m")  # 7 um rms: fine
    with pytest.raises(ValueError, match=r"1e-02 m|0.01 m|shaft displacement rms 0.0"):
        check_amplitude(1.4e-2 * np.sin(np.arange(1000) * 0.3), x, "m")  # 1e-2 m rms on a small rotor
    with pytest.raises(ValueError, match="--units um"):
        check_amplitude(x * 1e-6, x * 1e-6, "um")  # metres declared as um: 7e-12 m


def test_non_uniform_time_is_a_clear_error():
    t = REC["t"].copy()
    t[5000:] += 0.25  # a jump: missing samples without NaNs
    with pytest.raises(ValueError, match="non-uniform t"):
        check_time(t)
    with pytest.raises(ValueError, match="non-uniform t"):
        diagnose_record(t, REC["x"], REC["y"], REC["key"])
    t2 = REC["t"].copy()
    t2[100] = t2[99]
    with pytest.raises(ValueError, match="strictly increasing"):
        check_time(t2)


def test_nan_gaps_drop_the_windows_they_touch():
    x, y = REC["x"].copy(), REC["y"].copy()
    fs = 512.0
    x[int(20.3 * fs):int(23.1 * fs)] = np.nan   # 2.8 s gap in x
    y[int(40.05 * fs)] = np.nan                  # one sample in y
    *_, bands0, info0 = prepare_record(REC["t"], REC["x"], REC["y"], REC["key"], 2.0)
    t, xx, yy, _, _, _, bands, info = prepare_record(REC["t"], x, y, REC["key"], 2.0)
    assert info0["windows_dropped_nan"] == 0
    # the windows of the clean layout that hold a gap sample (t index of the kept span)
    t0 = t[0]
    gaps = [(20.3, 23.1), (40.05, 40.05 + 1 / fs)]
    touched = sum(any(t0 + b0 / fs < g1 and t0 + b1 / fs > g0 for g0, g1 in gaps)
                  for b0, b1 in zip(bands0.start, bands0.stop))
    assert touched >= 3
    assert info["windows_dropped_nan"] == touched == len(bands0) - len(bands)
    assert info["gap_samples_input"] == int((~(np.isfinite(x) & np.isfinite(y))).sum())
    kept = set(zip(bands.start.tolist(), bands.stop.tolist()))
    assert kept <= set(zip(bands0.start.tolist(), bands0.stop.tolist()))


def test_nan_gap_record_is_diagnosed_and_the_report_says_how_many(tmp_path):
    rec = dict(REC)
    rec["x"] = REC["x"].copy()
    rec["x"][12000:13500] = np.nan
    f = _save(tmp_path, rec)
    out = tmp_path / "o.json"
    r = CliRunner().invoke(app, ["diagnose", "--measured", str(f), "--json", str(out)])
    assert r.exit_code == 0, r.output
    d = json.loads(out.read_text())
    n = d["info"]["input"]["windows_dropped_nan"]
    assert n >= 2
    assert f"{n} window(s) dropped for NaN gaps" in d["explanation"]
    assert d["cause"] == "none", d["explanation"]


def test_thresholds_scale_with_record_length_and_a_minimum_length():
    assert thresholds(12) == (GAIN_MIN, DELTA_MIN) == thresholds(40)
    g6, d6 = thresholds(6)
    assert g6 == pytest.approx(GAIN_MIN * np.sqrt(2)) and d6 == pytest.approx(DELTA_MIN * np.sqrt(2))
    short = measure(draw_case(5, "none", duration=15.0, exact_duration=True))
    with pytest.raises(ValueError, match=f"need at least {MIN_BANDS}"):
        prepare_record(short["t"], short["x"], short["y"], short["key"], 2.0)


@pytest.mark.parametrize("seed", [301, 302])
def test_short_healthy_record_is_not_a_false_alarm(seed):
    rec = measure(draw_case(seed, "none", duration=30.0, exact_duration=True))
    d = diagnose_record(rec["t"], rec["x"], rec["y"], rec["key"], keep_features=False)
    assert d.info["gain_min"] > GAIN_MIN  # 30 s: ~7 held-out bands, widened thresholds
    assert d.cause == "none", d.explanation


@pytest.mark.parametrize("angles", [(45.0, 135.0), (-45.0, 45.0), (10.0, 70.0), (90.0, 0.0)])
def test_probes_at_any_angle_resolve_into_the_machine_axes(angles):
    from service.diagnosis.checks import to_machine_axes

    rng = np.random.default_rng(1)
    x, y = rng.standard_normal(50), rng.standard_normal(50)
    a1, a2 = np.radians(angles)
    p1, p2 = x * np.cos(a1) + y * np.sin(a1), x * np.cos(a2) + y * np.sin(a2)
    gx, gy = to_machine_axes(p1, p2, angles)
    assert np.allclose(gx, x, atol=1e-12) and np.allclose(gy, y, atol=1e-12)


def test_nearly_parallel_probes_are_refused():
    from service.diagnosis.checks import to_machine_axes

    with pytest.raises(ValueError, match="parallel"):
        to_machine_axes(np.ones(3), np.ones(3), (45.0, 50.0))


def test_a_record_from_probes_at_45_deg_is_diagnosed_as_from_x_y_probes(tmp_path):
    """API 670 probes at +-45 deg from the vertical (45 and 135 deg from the horizontal): with the angles
    given, the diagnosis sees the machine's x and y again: the same verdict and calibration."""
    rec = measure(draw_case(102, "support_anisotropy", duration=60.0))  # as test_hidden_effect_fast
    a1, a2 = np.radians([45.0, 135.0])
    probes = dict(rec, x=rec["x"] * np.cos(a1) + rec["y"] * np.sin(a1), y=rec["x"] * np.cos(a2) + rec["y"] * np.sin(a2))
    plain = diagnose_record(rec["t"], rec["x"], rec["y"], rec["key"], keep_features=False)
    f = _save(tmp_path, probes)
    out = tmp_path / "o.json"
    r = CliRunner().invoke(app, ["diagnose", "--measured", str(f), "--probe-angles", "45,135", "--json", str(out)])
    assert r.exit_code == 0, r.output
    d = json.loads(out.read_text())
    assert d["info"]["input"]["probe_angles_deg"] == [45.0, 135.0]
    assert d["cause"] == plain.cause == "support_anisotropy", d["explanation"]
    assert d["calibration"]["stiffness_scale"] == pytest.approx(plain.calibration["stiffness_scale"], rel=1e-6)
    bad = CliRunner().invoke(app, ["diagnose", "--measured", str(f), "--probe-angles", "45", "--json", str(out)])
    assert bad.exit_code == 2 and "--probe-angles" in bad.output
