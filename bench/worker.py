"""Single-process worker benchmark: windows/s through ``Worker.process_batch`` on SQLite and PostgreSQL.

    .venv/bin/python bench/worker.py                          # 200 machines x 10 s, both paths, both databases
    .venv/bin/python bench/worker.py --machines 400 --seconds 5 --db sqlite
    .venv/bin/python bench/worker.py --profile fast --db sqlite   # cProfile of one path, top 30 by cumulative time

The load is what ``bench/cluster.py`` publishes (M machines x 1 point x (x, y, angle), 512 samples at
512 Hz, every 5th second a lightly damped window that activates a damping-floor rule and the next
one clears it), encoded frames fed in queue batches of ``--batch`` (the worker's drain size) to a
worker without Zenoh (publishers collect nothing). Both paths run in the same process on the same
frames, each on its own fresh database: ``legacy`` (``worker_path("legacy")``: per-window
identify_window, save_window, evaluate) and ``fast`` (the default worker: cached ids and rules, bulk
ingest, batched alarm evaluation, identification stacked across points). Ident config as the
cluster's workers: order 2, 2 harmonics, forgetting 0.99.

One JSON line: per database and path windows/s, ms/window (wall), cpu_ms_per_window (this
process's CPU time: the worker's own cost, less sensitive to the machine's load than the wall
rate; PostgreSQL's server CPU is not in it), stored count; ``speedup`` fast/legacy (wall).
The machine is shared: the ratio measured in one run is the figure to quote, not the absolute rate.
The script also drives the worker of commits before issue #17 (``Worker(fast=...)``), so one copy
of it measures an old and a new tree alike (docs/worker-throughput.md).
Not part of the test suite.
"""
from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from cluster import FS, SITES, N, ar2_windows, drop_database, fresh_database  # noqa: E402
from sqlalchemy import func, select  # noqa: E402

from schemas.alarms import AlarmRuleIn, RuleKind, RuleSpec  # noqa: E402
from schemas.wire import TransientState, WindowHeader, encode_window  # noqa: E402


class NullBus:
    """Stands in for the Zenoh session: publishers that drop what they are given."""

    class _P:
        def put(self, payload) -> None:
            pass

    def declare_publisher(self, key, **_):
        return self._P()


def frames(machines: int, seconds: int) -> list[bytes]:
    normal = ar2_windows(8, 0.05, seed=1)
    fault = ar2_windows(2, 0.005, seed=2)
    t_base = 1_800_000_000_000_000_000
    out = []
    for sec in range(seconds):
        for i in range(machines):
            data = fault[sec % 2] if sec % 5 == 4 else normal[(sec + i) % 8]
            h = WindowHeader(site=SITES[i % 2], machine=f"m{i:04d}", point="p1", seq=sec,
                             t0_ns=t_base + sec * 1_000_000_000, fs=FS, n=N, channels=["x", "y", "angle"],
                             units=["m", "m", "rad"], speed_rpm=1500.0, state=TransientState.steady)
            out.append(encode_window(h, data))
    return out


def run(path: str, db_url: str, data: list[bytes], machines: int, batch: int, profile: bool) -> dict:
    from service.alarms import create_rule
    from service.ident import IdentConfig
    from service.store import models
    from service.store.db import init_db, make_engine, session_factory
    from service.store.partitions import forget_partitions
    from service.store.repository import ensure_point
    from service.worker import Worker

    forget_partitions()
    engine = make_engine(db_url)
    init_db(engine)
    Session = session_factory(engine)
    with Session() as s:  # machines registered beforehand, as bench/cluster.py does: steady state, not first sight
        for i in range(machines):
            ensure_point(s, SITES[i % 2], f"m{i:04d}", "p1")
        create_rule(s, AlarmRuleIn(name="damping floor", spec=RuleSpec(kind=RuleKind.damping_floor, alert=0.02)))
        s.commit()
    ident = IdentConfig(order=2, harmonics=2, forgetting=0.99)
    try:
        from service.worker import worker_path
    except ImportError:   # a tree before issue #17: one Worker class with a fast flag
        w = Worker(NullBus(), Session, ident=ident, batch_size=batch, fast=(path == "fast"))
        w._warm_up()
    else:
        w = Worker(NullBus(), ident=ident, batch_size=batch, **worker_path(path, Session))
        w.pipeline.warm_up()
    prof = cProfile.Profile() if profile else None
    t, c = time.perf_counter(), time.process_time()
    if prof:
        prof.enable()
    for i in range(0, len(data), batch):
        w.process_batch(data[i:i + batch])
    if prof:
        prof.disable()
    dt, dc = time.perf_counter() - t, time.process_time() - c
    with Session() as s:
        stored = s.scalar(select(func.count()).select_from(models.Window))
    engine.dispose()
    if prof:
        pstats.Stats(prof, stream=sys.stderr).sort_stats("cumulative").print_stats(30)
    return {"windows_per_s": round(len(data) / dt, 1), "ms_per_window": round(dt / len(data) * 1e3, 3),
            "cpu_ms_per_window": round(dc / len(data) * 1e3, 3), "stored": stored, "alarms": w.stats.alarms,
            "failed": w.stats.failed}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--machines", type=int, default=200)
    ap.add_argument("--seconds", type=int, default=10, help="windows per machine")
    ap.add_argument("--batch", type=int, default=64, help="frames per process_batch call (the worker's drain size)")
    ap.add_argument("--db", default="sqlite,postgresql", help="comma-separated: sqlite, postgresql")
    ap.add_argument("--paths", default="legacy,fast")
    ap.add_argument("--pg-url", default=os.environ.get("POLEWATCH_TEST_PG_URL",
                                                       "postgresql+psycopg://postgres@127.0.0.1:5432/postgres"))
    ap.add_argument("--profile", default=None, help="cProfile this path (legacy or fast) to stderr")
    ap.add_argument("--quick", action="store_true", help="smoke run: 4 machines x 2 windows, SQLite only")
    args = ap.parse_args()
    if args.quick:
        args.machines, args.seconds, args.db = 4, 2, "sqlite"
    data = frames(args.machines, args.seconds)
    out: dict = {"machines": args.machines, "windows": len(data), "batch": args.batch}
    for db in args.db.split(","):
        res = {}
        for path in args.paths.split(","):
            if db == "sqlite":
                with tempfile.TemporaryDirectory(prefix="pw-bench-worker-") as tmp:
                    res[path] = run(path, f"sqlite:///{tmp}/pw.db", data, args.machines, args.batch, args.profile == path)
            else:
                url = fresh_database(args.pg_url)
                try:
                    res[path] = run(path, url, data, args.machines, args.batch, args.profile == path)
                finally:
                    drop_database(url, args.pg_url)
            print(db, path, json.dumps(res[path]), file=sys.stderr)
        if "legacy" in res and "fast" in res:
            res["speedup"] = round(res["fast"]["windows_per_s"] / res["legacy"]["windows_per_s"], 2)
        out[db] = res
    print(json.dumps(out))


if __name__ == "__main__":
    main()
