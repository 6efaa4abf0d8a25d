"""Every bench script still runs: ``--quick`` (tiny sizes, seconds) prints one JSON line with its keys.

No timing is asserted (the figures are the benches' business); what is checked is that the script
runs to the end, prints exactly one JSON line on stdout, that the line has the keys the docs quote,
and the invariants a smoke run can hold (nothing published is lost, every window stored).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SHARED = Path(os.environ.get("POLEWATCH_SHARED", ROOT.parent / "shared"))


def _archive(d):
    on = d["sqlite"]
    assert on["stored"] == on["archived"] == d["windows"] and on["archived_off"] == 0 and on["failed"] == 0
    assert on["bit_identical"] and 0 < on["ratio"] < 1 and 0 < d["codec"]["ratio"] < 1


def _cluster(d):
    [step] = d["steps"]
    assert step["machines"] == 2 and step["windows_published"] > 0
    assert step["windows_stored"] == step["windows_published"] and step["not_stored_after_drain"] == 0
    assert d["sustained_machines"] == 2


def _edge(d):
    assert d["publish"]["received"] == d["publish"]["windows"] == 300
    assert d["latency_at_50_per_s"]["acked_fraction"] == 1.0


def _worker(d):
    for path in ("legacy", "fast"):
        assert d["sqlite"][path]["stored"] == d["windows"] and d["sqlite"][path]["failed"] == 0


def _simulate(d):
    assert d["ross"] == "skipped (--quick)"
    assert 0 <= d["linear"]["err_rms"] < 1 and 0 <= d["nonlinear_short"]["err_rms"] < 1


def _rk4(d):
    assert d["sealed_prediction_s"]["conditions"] > 0
    assert set(d["heldout"]) >= {"nominal", "extended", "empirical"}


def _diagnose_fe(d):
    assert set(d["fe"]) == {"aniso 1.2 seed 11", "aniso 1.2 seed 11 second mode"}
    for r in d["fe"].values():
        assert r["diagnosed"] in {"support_anisotropy", "looseness", "preload", "unexplained", "none"}
    # the second mode changes the model's features, so the candidates' gains differ
    assert d["fe"]["aniso 1.2 seed 11"]["gains"] != d["fe"]["aniso 1.2 seed 11 second mode"]["gains"]
    assert d["edges"]["cases"] == 2 and set(d["edges"]["right_at_edge"].values()) <= {0, 1, 2}


# script -> (extra arguments, top-level keys, further checks)
BENCHES = {
    "api.py": ((), {"repeats", "presence", "alarm"}, None),
    "archive.py": ((), {"machines", "windows", "codec", "sqlite"}, _archive),
    "cluster.py": ((), {"path", "steps", "sustained_machines", "lag_grows_at", "target"}, _cluster),
    "diagnose.py": ((), {"record_s", "samples", "diagnose_s", "model_evaluation_s", "ratio_to_one_evaluation", "cause"}, None),
    "diagnose_fe.py": ((), {"fe", "edges"}, _diagnose_fe),
    "edge.py": ((), {"publish", "pipeline", "latency_at_50_per_s"}, _edge),
    "ident.py": ((), {"core_ar2_50ch_cpu", "core_arx2_k2_50ch_cpu", "padasip_rls_cpu", "statsmodels_recursivels_cpu",
                      "ratio_core_ar2_50ch_vs_padasip_rls"}, None),
    "ident_many.py": ((), {"points", "windows", "many_ms_per_window", "window_ms_per_window", "speedup"}, None),
    "measured.py": (("--no-figures",), {"cwru", "wuhan", "cwru_cross_size", "seconds"}, None),
    "rk4.py": ((), {"modes", "cause", "gain", "heldout", "study", "sealed_prediction_s", "total_s"}, _rk4),
    "simulate.py": ((), {"resonance_s", "window_s", "linear", "nonlinear_short", "ross"}, _simulate),
    "store.py": ((), {"sqlite_save_window_rows_s", "sqlite_save_windows_rows_s_batch50"}, None),
    "worker.py": ((), {"machines", "windows", "sqlite"}, _worker),
}


def test_every_bench_script_has_a_smoke_run():
    assert {p.name for p in (ROOT / "bench").glob("*.py")} == set(BENCHES)


@pytest.mark.timeout(600)
@pytest.mark.parametrize("script", sorted(BENCHES))
def test_quick_run_prints_one_json_line_with_its_keys(script, tmp_path):
    args, keys, check = BENCHES[script]
    if script == "rk4.py" and not (SHARED / "data" / "measured" / "rk4").is_dir():
        pytest.skip(f"RK-4 data not present in {SHARED}/data/measured (set POLEWATCH_SHARED)")
    if script == "measured.py" and not (SHARED / "data" / "measured" / "cwru").is_dir():
        pytest.skip(f"measured data not present in {SHARED}/data/measured (set POLEWATCH_SHARED)")
    env = dict(os.environ, PYTHONPATH=str(ROOT), POLEWATCH_SHARED=str(SHARED))
    proc = subprocess.run([sys.executable, str(ROOT / "bench" / script), "--quick", *args], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=540)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = [ln for ln in proc.stdout.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stdout[-2000:]
    doc = json.loads(lines[0])
    assert keys <= set(doc), sorted(keys - set(doc))
    if check is not None:
        check(doc)


@pytest.mark.timeout(600)
def test_cluster_quick_with_a_transient_and_the_diagnoser(tmp_path):
    """Issue #16: a simulated run-up is archived, gets order vectors, closes and is diagnosed."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), POLEWATCH_SHARED=str(SHARED))
    proc = subprocess.run([sys.executable, str(ROOT / "bench" / "cluster.py"), "--quick", "--transients", "1",
                           "--diagnoser", "--ramp-s", "30", "--diagnosis-drain", "300"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=540)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = [ln for ln in proc.stdout.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stdout[-2000:]
    doc = json.loads(lines[0])
    _cluster(doc)
    [step] = doc["steps"]
    assert step["transients"] == 1 and step["preroll_s"] > 0 and "diagnoser" in step["cpu_cores"]
    arch = step["archive"]["after_drain"]
    assert arch["archived_by_kind"].get("transient", 0) >= 30 and arch["order_rows"] > 0
    assert arch["runs"] == arch["runs_closed"] == 1
    assert step["diagnoses"]["after_drain"] == {"done": 1} and len(step["diagnoses"]["seconds_each"]) == 1
