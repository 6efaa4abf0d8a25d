"""bench/ident.py still runs and prints its one JSON line (no timing is asserted)."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_bench_quick_prints_one_json_line():
    out = subprocess.run([sys.executable, str(ROOT / "bench" / "ident.py"), "--quick"],
                         capture_output=True, text=True, timeout=600, check=True).stdout
    lines = [ln for ln in out.splitlines() if ln.strip()]
    assert len(lines) == 1
    doc = json.loads(lines[0])
    for key in ("core_ar2_50ch_cpu", "core_arx2_k2_50ch_cpu", "padasip_rls_cpu",
                "statsmodels_recursivels_cpu", "ratio_core_ar2_50ch_vs_padasip_rls"):
        assert doc[key] > 0
