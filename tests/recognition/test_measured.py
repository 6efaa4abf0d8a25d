"""Acceptance on the real measured data: cross-load CWRU, stratified k-fold WuHan, vs baselines.

Windows are subsampled (30 per CWRU record, spread over the record) to keep the run short; the
full evaluation is `bench/measured.py`.
"""
from __future__ import annotations

import pytest

from service.recognition.evaluate import evaluate_cwru, evaluate_wuhan, pooled


@pytest.fixture(scope="module")
def cwru_folds(cwru_records):
    return evaluate_cwru(cwru_records, max_windows=30)


@pytest.fixture(scope="module")
def wuhan_folds(wuhan_records):
    return evaluate_wuhan(wuhan_records, k=5, repeats=1)


def test_cwru_cross_load_accuracy_and_not_worse_than_baselines(cwru_folds):
    assert [f.name for f in cwru_folds] == ["cwru load 0 -> 1", "cwru load 1 -> 0"]
    for fold in cwru_folds:
        acc = fold.accuracy("poles")
        assert acc >= 0.95, f"{fold.name}: pole accuracy {acc:.3f}"
        for base in ("stats_knn", "envelope_knn"):
            assert acc >= fold.accuracy(base), f"{fold.name}: poles {acc:.3f} < {base} {fold.accuracy(base):.3f}"
        assert fold.record_accuracy() == 1.0
        assert set(fold.y_true) == {"normal", "inner_race", "ball", "outer_race"}


def test_cwru_folds_never_share_windows(cwru_records):
    from service.recognition.evaluate import cwru_split

    a, b = cwru_split(cwru_records, 0), cwru_split(cwru_records, 1)
    assert not {r.name for r in a} & {r.name for r in b}
    (na,), (nb,) = [r for r in a if r.label == "normal"], [r for r in b if r.label == "normal"]
    assert len(na.x) + len(nb.x) == len(next(r for r in cwru_records if r.label == "normal").x)


def test_wuhan_kfold_accuracy_and_not_worse_than_baseline(wuhan_folds):
    assert len(wuhan_folds) == 5 and sum(len(f.y_true) for f in wuhan_folds) == 120
    acc, cm = pooled(wuhan_folds, "poles_open")  # open set: a record called unknown counts as wrong
    base, _ = pooled(wuhan_folds, "stats_knn")
    assert acc >= 0.97, f"WuHan pole accuracy {acc:.3f}\n{cm}"
    assert acc >= base, f"WuHan poles {acc:.3f} < baseline {base:.3f}"


@pytest.mark.slow
def test_full_protocol_all_windows_and_repeated_folds(cwru_records, wuhan_records):
    """The bench protocol without subsampling: every CWRU window, WuHan 5-fold x 5 shuffles."""
    for fold in evaluate_cwru(cwru_records):
        assert fold.accuracy("poles") >= 0.95
        assert fold.accuracy("poles") >= max(fold.accuracy("stats_knn"), fold.accuracy("envelope_knn"))
    folds = evaluate_wuhan(wuhan_records, k=5, repeats=5)
    acc, _ = pooled(folds, "poles_open")
    assert acc >= 0.97 and acc >= pooled(folds, "stats_knn")[0]
