"""GET /api/v1/runs/{run_id}/samples: a run's archived samples as Parquet or CSV in the identify /
diagnose input format; the downloaded file is read by ``service.ident.io.read_record`` and by
``polewatch diagnose``'s ``load_record`` and holds exactly the archived samples."""
from __future__ import annotations

import numpy as np
import pytest
from sqlalchemy import select

from polewatch.commands.diagnose import load_record
from schemas.wire import TransientState, WindowHeader
from service.ident.io import read_record
from service.store import models as m
from service.store.archive import ArchiveItem, save_samples
from service.store.writes import save_windows

T0 = 1_800_000_000_000_000_000
FS, N, F_ROT = 512.0, 512, 24.7


def _samples(seq: int) -> np.ndarray:
    i = seq * N + np.arange(N)
    ph = 2 * np.pi * F_ROT * i / FS
    noise = np.random.default_rng(seq).standard_normal((2, N)) * 2e-7
    return np.vstack([30e-6 * np.cos(ph) + noise[0], 25e-6 * np.sin(ph) + noise[1], np.mod(ph, 2 * np.pi)]).astype("<f4")


def _run(sessions, archived=(0, 1, 3), points=("de",)) -> tuple[int, dict]:
    """A startup of 4 windows per point, the given seqs archived; (run id, {(point, seq): samples})."""
    sent = {}
    with sessions() as s:
        for p in points:
            hs = [WindowHeader(site="plant", machine="pump1", point=p, seq=q, t0_ns=T0 + q * 10**9, fs=FS, n=N,
                               channels=["x", "y", "angle"], units=["m", "m", "rad"], speed_rpm=1482.0,
                               state=TransientState.startup, run_id="pump1:startup:1") for q in range(4)]
            save_windows(s, [(h, []) for h in hs])
            save_samples(s, [ArchiveItem(h, _samples(h.seq)) for h in hs if h.seq in archived])
            sent.update({(p, h.seq): _samples(h.seq) for h in hs})
        s.commit()
        return s.scalar(select(m.Run.id)), sent


def _expected(sent, point, archived, n_windows=4):
    x = np.full(n_windows * N, np.nan)
    for q in archived:
        x[q * N:(q + 1) * N] = sent[(point, q)][0]
    return x


@pytest.mark.parametrize("fmt", ["parquet", "csv"])
def test_download_is_the_identify_and_diagnose_input(api, tmp_path, fmt):
    rid, sent = _run(api.sessions)
    r = api.get(f"/api/v1/runs/{rid}/samples", params={"format": fmt})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("application/vnd.apache.parquet" if fmt == "parquet" else "text/csv")
    assert f'filename="run-{rid}-de.{fmt}"' in r.headers["content-disposition"]
    assert float(r.headers["x-sample-rate-hz"]) == FS and int(r.headers["x-t0-ns"]) == T0
    path = tmp_path / f"run.{fmt}"
    path.write_bytes(r.content)
    cols = read_record(path)
    assert list(cols) == ["t", "x", "y", "key", "angle"]
    assert cols["t"].size == 4 * N
    # the archived samples exactly (float32 -> float64 -> file -> float64), window 2 a NaN gap
    expected = _expected(sent, "de", (0, 1, 3))
    assert np.array_equal(cols["x"], expected, equal_nan=True)
    assert np.isnan(cols["y"][2 * N:3 * N]).all() and (cols["key"][2 * N:3 * N] == 0).all()
    rec = load_record(path, "m")
    assert set(rec) == {"t", "x", "y", "key"}
    assert np.array_equal(rec["x"], expected, equal_nan=True)
    pulses = np.flatnonzero(rec["key"])
    assert np.median(np.diff(pulses)) == pytest.approx(FS / F_ROT, abs=1)  # one pulse per turn


def test_parquet_carries_the_record_metadata(api, tmp_path):
    import json

    import pyarrow.parquet as pq

    rid, _ = _run(api.sessions)
    r = api.get(f"/api/v1/runs/{rid}/samples")  # parquet by default
    path = tmp_path / "run.parquet"
    path.write_bytes(r.content)
    meta = json.loads(pq.read_schema(path).metadata[b"polewatch"])
    assert meta == {"run_id": rid, "point": "de", "fs_hz": FS, "t0_ns": T0,
                    "units": {"t": "s", "x": "m", "y": "m", "key": "1", "angle": "rad"}, "windows": 3}


def test_point_choice(api, tmp_path):
    rid, sent = _run(api.sessions, archived=(0, 1, 2, 3), points=("de", "nde"))
    r = api.get(f"/api/v1/runs/{rid}/samples", params={"format": "csv", "point": "nde"})
    assert r.status_code == 200 and f"run-{rid}-nde.csv" in r.headers["content-disposition"]
    path = tmp_path / "nde.csv"
    path.write_bytes(r.content)
    assert np.array_equal(read_record(path)["x"], _expected(sent, "nde", range(4)))
    r = api.get(f"/api/v1/runs/{rid}/samples", params={"point": "xx"})
    assert r.status_code == 404 and f"run {rid}" in r.json()["detail"] and "'xx'" in r.json()["detail"]


def test_not_found_names_the_run(api):
    r = api.get("/api/v1/runs/777/samples")
    assert r.status_code == 404 and r.json()["detail"] == "run 777 not found"
    rid, _ = _run(api.sessions, archived=())
    r = api.get(f"/api/v1/runs/{rid}/samples")
    assert r.status_code == 404 and r.json()["detail"] == f"run {rid} has no archived samples"


def test_auth_and_bad_format(api):
    rid, _ = _run(api.sessions)
    assert api.client.get(f"/api/v1/runs/{rid}/samples").status_code == 401
    assert api.get(f"/api/v1/runs/{rid}/samples", params={"format": "xlsx"}).status_code == 422
    assert api.get(f"/api/v1/runs/{rid}/samples", role="viewer").status_code == 200
