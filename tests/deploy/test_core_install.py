"""The core install (no extras) runs the pipeline, and each optional part names its extra.

The optional packages are hidden from a fresh interpreter by an import hook, which is what a
`pip install .` without extras leaves: the worker, the edge and the API import and start their
command lines; `opcua`, `plot` and a Parquet record fail with the extra to install.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OPTIONAL = ("asyncua", "matplotlib", "nptdms", "pyarrow", "sklearn")

HIDE = f"""
import importlib.abc, sys
OPTIONAL = {OPTIONAL!r}
class Hide(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in OPTIONAL:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
        return None
sys.meta_path.insert(0, Hide())
"""


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", HIDE + code], cwd=ROOT, capture_output=True, text=True, timeout=240,
                          env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT), "HOME": str(ROOT / "var")})


def test_worker_edge_and_api_start_without_the_extras():
    r = _run("""
import json
from typer.testing import CliRunner
import service.worker, edge.agent, edge.sources.sim
from service.api.app import create_app
from service.api.settings import Settings
from polewatch.cli import app
create_app(Settings(db_url="sqlite://", presence=False))
codes = {c: CliRunner().invoke(app, [c, "--help"]).exit_code for c in ("worker", "edge", "serve", "router", "demo")}
print(json.dumps({"codes": codes, "loaded": sorted(m for m in sys.modules if m.split(".")[0] in OPTIONAL)}))
""")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert set(out["codes"].values()) == {0}, out
    assert out["loaded"] == []


def test_optional_parts_name_their_extra(tmp_path):
    (tmp_path / "run.parquet").write_bytes(b"PAR1 not read: pyarrow is missing")
    r = _run(f"""
import json
from typer.testing import CliRunner
from polewatch.cli import app
from schemas.optional import MissingExtra
from service.ident.io import read_record
res = {{}}
for cmd in (["opcua"], ["plot", "poles", "-i", "x.json", "-o", "x.png"]):
    out = CliRunner().invoke(app, cmd)
    res[cmd[0]] = [out.exit_code, out.output]
try:
    read_record(__import__("pathlib").Path({str(tmp_path / "run.parquet")!r}))
except MissingExtra as exc:
    res["parquet"] = [2, str(exc)]
except Exception as exc:
    res["parquet"] = [1, repr(exc)]
print(json.dumps(res))
""")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["opcua"][0] == 2 and "polewatch[opcua]" in res["opcua"][1], res
    assert res["plot"][0] == 2 and "polewatch[plots]" in res["plot"][1], res
    assert "polewatch[replay]" in res["parquet"][1], res
