"""`polewatch simulate` / `polewatch campbell`: files with the contracted columns and keys."""
import json

import numpy as np
from typer.testing import CliRunner

from polewatch.cli import app
from service.physics import campbell


def test_simulate_writes_t_x_y_key_csv(tmp_path):
    out = tmp_path / "run.csv"
    r = CliRunner().invoke(app, ["simulate", "--rig", "seed-a", "--profile", "startup", "--rpm-max", "3000", "--duration", "2",
                                 "--fs", "512", "--fault", "support_anisotropy:ratio=1.06", "--noise", "0.01", "--seed", "3",
                                 "--out", str(out)])
    assert r.exit_code == 0, r.output
    d = np.genfromtxt(out, delimiter=",", names=True)
    assert d.dtype.names[:4] == ("t", "x", "y", "key")
    assert len(d) == 1024 and np.allclose(np.diff(d["t"]), 1 / 512)
    assert d["key"].sum() >= 25 and np.abs(d["x"]).max() > 0


def test_simulate_rejects_unknown_fault(tmp_path):
    r = CliRunner().invoke(app, ["simulate", "--fault", "wobble:x=1", "--out", str(tmp_path / "a.csv")])
    assert r.exit_code == 2 and "unknown fault" in r.output


def test_campbell_json(tmp_path):
    out = tmp_path / "c.json"
    r = CliRunner().invoke(app, ["campbell", "--rig", "seed-a", "--rpm-max", "6000", "--n-speeds", "4", "--json", str(out)])
    assert r.exit_code == 0, r.output
    d = json.loads(out.read_text())
    assert d["speed_rpm"] == [0.0, 2000.0, 4000.0, 6000.0]
    f = np.array(d["freq_hz"])
    # the CLI writes the library's eigenvalues (checked against ROSS to 1e-5 in test_vs_ross.py), not a rounding of them
    assert f.shape == (4, 8)
    np.testing.assert_allclose(f, campbell("seed-a", [0.0, 2000.0, 4000.0, 6000.0], n_modes=8).freq_hz, rtol=1e-12)
    assert set(sum(d["whirl"], [])) <= {"forward", "backward"}
