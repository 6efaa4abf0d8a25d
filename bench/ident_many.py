"""Batched identification (the worker's fast path) against per-window identification, same run.

    .venv/bin/python bench/ident_many.py                      # 200 points x 10 windows, batches of 64
    .venv/bin/python bench/ident_many.py --points 400 --windows 5 --batch 64
    .venv/bin/python bench/ident_many.py --profile            # cProfile of the batched path, top 25

The load is the cluster's (``bench/cluster.py``): per point one window per second of (x, y) AR(2)
displacement at 44 Hz plus the shaft angle at 25 Hz, 512 samples at 512 Hz, every 5th second a
lightly damped window; ident config as the cluster's workers (order 2, 2 harmonics, forgetting
0.99). Each point carries its state from window to window. ``many``: windows of distinct points in
batches of ``--batch`` through :func:`service.ident.many.identify_many` (what
``Worker._identify_many`` calls); ``window``: the same windows one by one through
:func:`service.ident.identify_window`. Both paths run on the same windows in the same process,
after a warm-up; the figure to quote is the ratio (the machine is shared), and the results are
checked equal (mode ids exactly, numbers to round-off) before the timing is printed.

One JSON line: ms/window (process CPU time, best of ``--repeats``) per path, and ``speedup``.
Not part of the test suite.
"""
from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from cluster import FS, ar2_windows  # noqa: E402

from service.ident import IdentConfig, identify_window  # noqa: E402
from service.ident.many import identify_many  # noqa: E402

CONFIG = IdentConfig(order=2, harmonics=2, forgetting=0.99)


def load(points: int, windows: int) -> list[list[tuple[np.ndarray, np.ndarray]]]:
    """Per second, per point (y (2, N) float64, angle (N,) float64), as the worker decodes them."""
    normal = ar2_windows(8, 0.05, seed=1)
    fault = ar2_windows(2, 0.005, seed=2)
    out = []
    for sec in range(windows):
        row = []
        for i in range(points):
            d = fault[sec % 2] if sec % 5 == 4 else normal[(sec + i) % 8]
            row.append((d[:2].astype(np.float64), d[2].astype(np.float64)))
        out.append(row)
    return out


def run_window(data):
    states = [None] * len(data[0])
    res = []
    for row in data:
        for i, (y, a) in enumerate(row):
            est, states[i] = identify_window(y, FS, angle=a, config=CONFIG, state=states[i])
            res.append(est)
    return res


def run_many(data, batch):
    states = [None] * len(data[0])
    res = []
    for row in data:
        for b in range(0, len(row), batch):
            idx = range(b, min(b + batch, len(row)))
            got = identify_many([(row[i][0], FS, row[i][1], states[i]) for i in idx], CONFIG)
            for i, (est, st) in zip(idx, got):
                states[i] = st
                res.append(est)
    return res


def check_equal(a, b) -> None:
    for ea_w, eb_w in zip(a, b, strict=True):
        for ea, eb in zip(ea_w, eb_w, strict=True):
            assert (ea.ok, ea.reason) == (eb.ok, eb.reason)
            assert [(p.mode, p.harmonic) for p in ea.poles] == [(p.mode, p.harmonic) for p in eb.poles]
            for pa, pb in zip(ea.poles, eb.poles):
                np.testing.assert_allclose([pa.f_hz, pa.zeta, pa.f_sd], [pb.f_hz, pb.zeta, pb.f_sd], rtol=1e-9)


def timed(fn, repeats):
    best, out = np.inf, None
    for _ in range(repeats):
        c = time.process_time()
        out = fn()
        best = min(best, time.process_time() - c)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=200)
    ap.add_argument("--windows", type=int, default=10, help="windows per point")
    ap.add_argument("--batch", type=int, default=64, help="windows per identify_many call (the worker's drain size)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--profile", action="store_true", help="cProfile the batched path to stderr")
    ap.add_argument("--quick", action="store_true", help="smoke run: 4 points x 2 windows, 1 repeat")
    args = ap.parse_args()
    if args.quick:
        args.points, args.windows, args.repeats = 4, 2, 1
    data = load(args.points, args.windows)
    n = args.points * args.windows
    run_many(data[:1], args.batch)   # warm-up: numba load, first-call costs
    run_window(data[:1])
    if args.profile:
        prof = cProfile.Profile()
        prof.enable()
        run_many(data, args.batch)
        prof.disable()
        pstats.Stats(prof, stream=sys.stderr).sort_stats("tottime").print_stats(25)
        return
    t_many, r_many = timed(lambda: run_many(data, args.batch), args.repeats)
    t_win, r_win = timed(lambda: run_window(data), args.repeats)
    check_equal(r_many, r_win)
    print(json.dumps({"points": args.points, "windows": n, "batch": args.batch,
                      "many_ms_per_window": round(t_many / n * 1e3, 4),
                      "window_ms_per_window": round(t_win / n * 1e3, 4),
                      "speedup": round(t_win / t_many, 2)}))


if __name__ == "__main__":
    main()
