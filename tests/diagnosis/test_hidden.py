"""Hidden-effect tests: a cause (or none) is drawn at random and hidden in simulated measurements
with nuisances the diagnosis model does not have; diagnose sees only t, x, y, key and must name it.

The slow test runs >= 30 random cases per cause over a process pool and asserts >= 90 % accuracy
overall and <= 10 % false alarms on `none` (run: make test-slow, or
`.venv/bin/python -m pytest -m slow tests/diagnosis`). Its table is printed and also written by
`bench/diagnose.py --hidden N`.
"""
import inspect
import os
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from service.diagnosis.diagnose import diagnose_record
from service.diagnosis.hidden import draw_case, measure
from service.diagnosis.reduced import FAULTS

DURATION_FAST = 60.0     # [s] startup 0 -> ~7000 rpm: shorter than the seed's 140 s to stay quick
DURATION_SLOW = 140.0    # [s] the seed's startup (design notes section 3): 0 -> 7000 rpm in 140 s


def run_case(args):
    seed, cause, duration = args
    case = draw_case(seed, cause, duration=duration)
    rec = measure(case)
    d = diagnose_record(rec["t"], rec["x"], rec["y"], rec["key"], "seed-a", keep_features=False)
    return cause, d.cause, d.gain


def test_measure_hands_over_only_the_probe_record():
    rec = measure(draw_case(1, "rub", duration=20.0))
    assert set(rec) == {"t", "x", "y", "key"}
    # and the diagnosis has no way to receive the draw
    params = set(inspect.signature(diagnose_record).parameters)
    assert not params & {"case", "cause_truth", "truth", "model"}


def test_generator_draws_every_cause_and_varies_nuisances():
    cases = [draw_case(s, duration=20.0) for s in range(40)]
    assert {c.cause for c in cases} == set(FAULTS)
    assert np.std([c.model.f0 for c in cases]) > 0.3
    assert np.std([c.rpm_max for c in cases]) > 50


@pytest.mark.parametrize("seed,cause", [(101, "none"), (102, "support_anisotropy"), (103, "misalignment"), (104, "oil_whirl")])
def test_hidden_effect_fast(seed, cause):
    truth, got, gain = run_case((seed, cause, DURATION_FAST))
    assert got == truth, f"hid {truth}, diagnosed {got} (gain {gain:.2f})"


@pytest.mark.slow
@pytest.mark.timeout(7200)
def test_hidden_effect_accuracy_30_per_cause():
    n = int(os.environ.get("POLEWATCH_HIDDEN_PER_CAUSE", "30"))
    jobs = [(10_000 + 100 * i + j, c, DURATION_SLOW) for j, c in enumerate(FAULTS) for i in range(n)]
    with ProcessPoolExecutor(max_workers=int(os.environ.get("POLEWATCH_WORKERS", "2"))) as ex:
        results = list(ex.map(run_case, jobs, chunksize=1))
    table = {c: {} for c in FAULTS}
    for truth, got, _ in results:
        table[truth][got] = table[truth].get(got, 0) + 1
    acc = np.mean([t == g for t, g, _ in results])
    false_alarm = 1 - table["none"].get("none", 0) / n
    print("\nconfusion (row: hidden cause, columns: diagnosed)")
    for c in FAULTS:
        print(f"  {c:20s} {table[c]}")
    print(f"accuracy {acc:.3f}, false alarms on none {false_alarm:.3f}, cases {len(results)}")
    assert acc >= 0.90
    assert false_alarm <= 0.10


def test_reference_run_freezes_calibration():
    # two runs of one healthy machine (same draw, other noise and key mark): with the first as the
    # healthy reference the second is still `none`, and the calibration says it came from the reference
    case = draw_case(105, "none", duration=DURATION_FAST)
    ref = measure(case)
    other = measure(type(case)(**{**case.__dict__, "seed": case.seed + 1}))
    d = diagnose_record(other["t"], other["x"], other["y"], other["key"], "seed-a", reference=ref,
                        keep_features=False)
    assert d.calibration["reference"] is True
    assert d.cause == "none", d.explanation
