"""Benchmark of `diagnose` on a 140 s record, and the hidden-effect confusion table.

    .venv/bin/python bench/diagnose.py                 # time diagnose_record on 140 s (target < 60 s)
    .venv/bin/python bench/diagnose.py --hidden 3      # 3 random cases per cause: confusion table
    .venv/bin/python bench/diagnose.py --hidden 30 --duration 60 --workers 2
    .venv/bin/python bench/diagnose.py --hidden 20 --duration 60 --seed0 50000 --out T2.json
                                                       # the tuning set (generator and model with the second mode, the default)
    .venv/bin/python bench/diagnose.py --quick         # smoke run: a 26 s record (just above the 10-band minimum), no warm-up

The timing is also given as a ratio against a peer measured in the same run: one model
evaluation (simulate 140 s + extract its features), which is what the diagnosis repeats.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
from diagnose_fe import replay_fields  # bench/, the script's own directory

from service.diagnosis.diagnose import diagnose_record
from service.diagnosis.hidden import draw_case, measure
from service.diagnosis.reduced import FAULTS


def one(args):
    seed, cause, duration, second = args
    case = draw_case(seed, cause, duration=duration, second_mode=second)
    rec = measure(case)
    t0 = time.perf_counter()
    d = diagnose_record(rec["t"], rec["x"], rec["y"], rec["key"], "seed-a", second_mode=second)
    sec = time.perf_counter() - t0
    return {"seed": seed, "hidden": cause, "gain": d.gain, "seconds": sec,
            "heldout_nominal": d.calibration["nominal_heldout_error"],
            "magnitude": {k: float(v) for k, v in case.magnitude.items()},
            "before": d.candidates[0].heldout_error_before if d.candidates else None} | replay_fields(d)


def timing(duration: float, warm: bool = True) -> dict:
    from service.diagnosis.diagnose import prepare_record
    from service.diagnosis.model import Run, nominal_reduced

    if warm:
        one((1, "none", 26.0, False))  # compile and warm caches (>= 10 bands: the minimum length)
    case = draw_case(2024, "support_anisotropy", duration=duration, exact_duration=True)
    rec = measure(case)
    t, x, y, phi, om, fs, bands, _ = prepare_record(rec["t"], rec["x"], rec["y"], rec["key"], 2.0)
    run = Run(t, phi, om, fs, bands)
    m = nominal_reduced("seed-a")
    t0 = time.perf_counter()
    for _ in range(3):
        run.features(m)
    peer = (time.perf_counter() - t0) / 3
    t0 = time.perf_counter()
    d = diagnose_record(rec["t"], rec["x"], rec["y"], rec["key"], "seed-a", keep_features=False)
    sec = time.perf_counter() - t0
    return {"record_s": duration, "samples": int(rec["t"].size), "diagnose_s": sec,
            "model_evaluation_s": peer, "ratio_to_one_evaluation": sec / peer,
            "evaluations": d.info["model_evaluations"], "cause": d.cause, "hidden": "support_anisotropy"}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--hidden", type=int, default=0, help="cases per cause for a confusion table (0: timing only)")
    ap.add_argument("--duration", type=float, default=140.0, help="record length [s]")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed0", type=int, default=10_000)
    ap.add_argument("--causes", default=",".join(FAULTS))
    ap.add_argument("--out", type=Path, default=None, help="write the per-case results as JSON")
    ap.add_argument("--second-mode", dest="second_mode", action="store_true", default=True,
                    help="generator and diagnosis with the rig's second mode (the default; kept for old command lines)")
    ap.add_argument("--one-mode", dest="second_mode", action="store_false",
                    help="generator and diagnosis with the first mode only (the runs logged before 24 Dec 2026)")
    ap.add_argument("--quick", action="store_true", help="timing on a 26 s record without warm-up (smoke run)")
    a = ap.parse_args()
    if a.quick:
        print(json.dumps(timing(26.0, warm=False) | {"quick": True}))
        return
    if not a.hidden:
        print(json.dumps(timing(a.duration)))
        return
    causes = a.causes.split(",")
    jobs = [(a.seed0 + 100 * i + FAULTS.index(c), c, a.duration, a.second_mode) for c in causes for i in range(a.hidden)]
    with ProcessPoolExecutor(max_workers=a.workers) as ex:
        res = list(ex.map(one, jobs, chunksize=1))
    table = {c: {} for c in causes}
    for r in res:
        table[r["hidden"]][r["diagnosed"]] = table[r["hidden"]].get(r["diagnosed"], 0) + 1
    acc = float(np.mean([r["hidden"] == r["diagnosed"] for r in res]))
    fa = 1 - table.get("none", {}).get("none", 0) / a.hidden if "none" in table else float("nan")
    for c in causes:
        print(f"{c:20s} {table[c]}")
    print(f"accuracy {acc:.3f}  false alarms on none {fa:.3f}  cases {len(res)}  "
          f"median diagnose {np.median([r['seconds'] for r in res]):.1f} s")
    if a.out:
        a.out.write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
