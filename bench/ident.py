"""Identification throughput, next to peers measured in the same run. Prints one JSON line.

    .venv/bin/python bench/ident.py            # full (about a minute on 2 cores)
    .venv/bin/python bench/ident.py --quick    # smoke run, small sizes

Figures are channel-samples per second (channels x samples / time), covariance included, from the
process CPU time (``*_cpu``, what a dedicated core would give; the shared 2-core machine makes wall
time swing with other people's load) and from wall time (``*_wall``):
every window is added to the exponentially weighted statistics (lambda = 0.999), solved, and its
poles get their z-plane and (f, zeta) covariances.

* ``core_*``: :func:`service.ident.identify_arrays`, the vectorised core (arrays out).
* ``window_*``: :func:`service.ident.identify_window`, the same plus Pole objects and mode tracking
  (the per-channel Python part the worker pays).
* ``padasip_rls``: padasip FilterRLS (mu = lambda) on the same AR(2) regressors, one sample at a time.
* ``statsmodels_recursivels``: statsmodels RecursiveLS fit on the same regression.
Each peer serves one channel at a time, so its channel-samples/s is the same for 1 or 1000 channels.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from service.ident import IdentConfig, identify_arrays, identify_window

FS = 512.0
N = 512
LAM = 0.999


def _signal(rng, C, n):
    from scipy.signal import lfilter

    from service.ident.poles import fzeta_to_z

    z0 = complex(fzeta_to_z(44.0, 0.05, FS))
    e = rng.standard_normal((C, n + 500))
    y = lfilter([1.0], [1.0, -2 * z0.real, abs(z0) ** 2], e, axis=1)[:, 500:] * 1e-6
    ang = 2 * np.pi * 25.0 * np.arange(n) / FS
    return y + 3e-6 * np.cos(ang), ang


def _rate(fn, samples, repeats):
    """(cpu rate, wall rate): best of ``repeats`` runs."""
    cpu = wall = np.inf
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        fn()
        wall = min(wall, time.perf_counter() - t)
        cpu = min(cpu, time.process_time() - c)
    return samples / max(cpu, 1e-9), samples / wall


def bench_ours(C, windows, harmonics, fn, repeats):
    rng = np.random.default_rng(0)
    y, ang = _signal(rng, C, N * windows)
    cfg = IdentConfig(order=2, harmonics=harmonics, forgetting=LAM)
    # warm-up: numba compile/load, and a state to continue from
    _, st0 = fn(y[:, :N], FS, angle=ang[:N] if harmonics else None, config=cfg)

    def run():
        st = None
        for w in range(windows):
            s = slice(w * N, (w + 1) * N)
            _, st = fn(y[:, s], FS, angle=ang[s] if harmonics else None, config=cfg, state=st)

    return _rate(run, C * N * windows, repeats)


def bench_padasip(n):
    import padasip as pa

    rng = np.random.default_rng(1)
    y, _ = _signal(rng, 1, n + 2)
    y = y[0] / 1e-6
    X = np.column_stack([y[1:-1], y[:-2]])
    d = y[2:]
    f = pa.filters.FilterRLS(n=2, mu=LAM, w="zeros")
    return _rate(lambda: f.run(d, X), n, 1)


def bench_statsmodels(n):
    import statsmodels.api as sm

    rng = np.random.default_rng(2)
    y, _ = _signal(rng, 1, n + 2)
    y = y[0] / 1e-6
    X = np.column_stack([y[1:-1], y[:-2]])
    d = y[2:]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return _rate(lambda: sm.RecursiveLS(d, X).fit(), n, 1)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes (smoke run)")
    args = ap.parse_args(argv)
    q = args.quick
    reps = 1 if q else 3
    many = 50 if q else 1000
    out = {"bench": "ident", "unit": "channel-samples/s", "window": N, "forgetting": LAM,
           "python": platform.python_version(), "numpy": np.__version__, "cpus": os.cpu_count()}
    w_many = 2 if q else 20
    w_one = 20 if q else 400
    for name, K in (("ar2", 0), ("arx2_k2", 2)):
        for C, W in ((1, w_one), (many, w_many)):
            for kind, fn in (("core", identify_arrays), ("window", identify_window)):
                cpu, wall = bench_ours(C, W, K, fn, reps)
                out[f"{kind}_{name}_{C}ch_cpu"] = cpu
                out[f"{kind}_{name}_{C}ch_wall"] = wall
    n_peer = 2000 if q else 20000
    out["padasip_rls_cpu"], out["padasip_rls_wall"] = bench_padasip(n_peer)
    out["statsmodels_recursivels_cpu"], out["statsmodels_recursivels_wall"] = bench_statsmodels(n_peer)
    for name in ("ar2", "arx2_k2"):
        for peer in ("padasip_rls", "statsmodels_recursivels"):
            out[f"ratio_core_{name}_{many}ch_vs_{peer}"] = out[f"core_{name}_{many}ch_cpu"] / out[f"{peer}_cpu"]
    print(json.dumps({k: (float(f"{v:.4g}") if isinstance(v, float) else v) for k, v in out.items()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
