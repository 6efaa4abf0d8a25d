"""Loaders and windowing of the measured records."""
from __future__ import annotations

import numpy as np
import pytest

from service.recognition.data import CWRU_CLASSES, detect_dataset, load_cwru_file, load_wuhan_file, shared_root, windows


def test_cwru_records_carry_location_labels_and_meta(cwru_records):
    assert {r.label for r in cwru_records} == set(CWRU_CLASSES)
    for r in cwru_records:
        assert r.fs == 12000.0 and 28.0 < r.shaft_hz < 30.5
        assert r.x.ndim == 1 and r.x.size > 100_000 and np.isfinite(r.x).all()
        assert r.meta["motor_load_hp"] in (0, 1)


def test_wuhan_records_are_balanced(wuhan_records):
    labels = [r.label for r in wuhan_records]
    assert {labels.count(c) for c in set(labels)} == {30} and len(set(labels)) == 4
    assert all(r.x.shape == (1024,) and r.fs == 2048.0 for r in wuhan_records)


def test_shared_root_follows_env(monkeypatch, tmp_path):
    monkeypatch.setenv("POLEWATCH_SHARED", str(tmp_path))
    assert shared_root() == tmp_path


def test_windows_spread_evenly_and_reject_short_input():
    x = np.arange(100.0)
    w = windows(x, 10)
    assert w.shape == (10, 10) and w[3, 0] == 30
    w = windows(x, 10, hop=5, max_windows=3)
    assert w.shape == (3, 10) and list(w[:, 0]) == [0, 45, 90]
    with pytest.raises(ValueError, match="shorter than one window"):
        windows(x[:5], 10)


def test_bad_files_are_named(tmp_path):
    p = tmp_path / "odd.npz"
    np.savez(p, y=np.zeros(3))
    with pytest.raises(ValueError, match="odd.npz"):
        detect_dataset(p)
    with pytest.raises(ValueError, match="odd.npz"):
        load_cwru_file(p)
    with pytest.raises(ValueError, match="odd.npz"):
        load_wuhan_file(p)


def test_unlabelled_wuhan_file_loads_as_unknown(tmp_path):
    p = tmp_path / "held.npz"
    np.savez(p, x=np.random.default_rng(0).normal(size=(2, 1024)).astype(np.float32))
    recs = load_wuhan_file(p)
    assert [r.label for r in recs] == ["unknown", "unknown"] and detect_dataset(p) == "wuhan"
