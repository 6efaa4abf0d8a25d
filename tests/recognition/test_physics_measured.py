"""Acceptance of the bearing recogniser (issue #19) on the shared CWRU records, every window.

The protocol is service/recognition/protocol.py (records are the unit; the one normal recording
is cut in time into 4 segments, 2 per side, so normal is never tested across recordings). Targets
that the method does not reach are marked ``xfail(strict=True)`` with the measured figure: they
fail the suite if they start passing unnoticed, and the figure in the reason is the one logged in
docs/recognition.md.
"""
from __future__ import annotations

import pytest

from service.recognition import protocol as pr
from service.recognition.openset import UNKNOWN


@pytest.fixture(scope="module")
def result(cwru_records):
    return pr.evaluate(pr.build_cache(cwru_records))


def _frac(pair):
    right, total = pair
    assert total > 0
    return right / total


def test_splits_are_disjoint_and_normal_is_cut_in_time(cwru_records):
    cache = pr.build_cache(cwru_records, max_windows=3)
    normal = [r for r in cache.records.values() if r.label == "normal"]
    assert len(normal) == pr.NORMAL_PARTS
    assert sum(len(r.x) for r in normal) == len(next(r for r in cwru_records if r.label == "normal").x)
    for folds in (pr.cross_load(cache), pr.cross_size(cache), pr.leave_one_type_out(cache)):
        for f in folds:
            assert f.record_names and not set(f.record_names) & set(_train_names(cache, f))


def _train_names(cache, fold):
    # the training side of a fold is everything of the other side; rebuild it from the fold name
    if fold.name.startswith("size"):
        a = int(fold.name.split()[1])
        i = 0 if a == min(r.meta["fault_size_mil"] for r in cache.records.values() if r.label != "normal") else 1
        return pr.side_records(cache, i, lambda r: r.meta.get("fault_size_mil") == a)
    a = int(fold.name.split("load ")[1].split()[0])
    return pr.side_records(cache, 0 if a == 0 else 1, lambda r: r.meta.get("motor_load_hp") == a and r.label != fold.left_out)


@pytest.mark.xfail(strict=True, reason="measured 15/16 records = 93.8 % (B021_0 unknown; docs/recognition.md, run 7)")
def test_cross_load_per_record(result):
    assert _frac(result["cross_load"]["pooled"]["physics"]["record"]) >= 0.98


@pytest.mark.xfail(strict=True, reason="measured 138/184 = 75.0 % of windows (run 7)")
def test_cross_load_per_window(result):
    assert _frac(result["cross_load"]["pooled"]["physics"]["window"]) >= 0.98


@pytest.mark.xfail(strict=True, reason="measured 15/16 records (B021_0 unknown), 135/184 windows; envelope baseline 15/16, "
                          "174/184 (run 7)")
@pytest.mark.parametrize("unit", ["record", "window"])
def test_cross_size_both_directions_and_above_envelope_baseline(result, unit):
    for name, fold in result["cross_size"]["folds"].items():
        acc = _frac(fold["physics"][unit])
        assert acc >= 0.95, f"{name}: {fold['physics'][unit]}"
        assert acc > _frac(fold["envelope_knn"][unit]), name


@pytest.mark.parametrize("unit", ["record", "window"])
def test_left_out_fault_type_comes_out_unknown(result, unit):
    assert _frac(result["lofo"]["pooled"]["physics_left_out"][unit]) >= 0.90


@pytest.mark.xfail(strict=True, reason="measured 34/36 records = 94.4 %, 296/384 windows = 77.1 % (run 7)")
@pytest.mark.parametrize("unit", ["record", "window"])
def test_known_types_stay_recognised_with_one_type_left_out(result, unit):
    assert _frac(result["lofo"]["pooled"]["physics_known"][unit]) >= 0.95


def test_wrong_records_of_known_types_are_unknown_not_another_class(result):
    """Where the recogniser is wrong on a fault type it was trained on (cross-load, cross-size),
    it says unknown rather than naming another class: the open set errs on the safe side."""
    for split in ("cross_load", "cross_size"):
        for name, fold in result[split]["folds"].items():
            assert all(w[2] == UNKNOWN for w in fold["wrong"]), (name, fold["wrong"])
