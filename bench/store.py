"""Store benchmark: ingest rate into SQLite and PostgreSQL, PostgreSQL query latency at scale.

    .venv/bin/python bench/store.py                 # 10^7 pole rows (several minutes)
    .venv/bin/python bench/store.py --rows 1000000  # scaled down

Prints one JSON line:
  ingest: pole rows/s through ``save_window`` (the worker's path: one transaction per window) and
          ``save_windows`` (50 windows per call and transaction) into SQLite and PostgreSQL; rows/s of a binary COPY
          bulk load into the indexed, partitioned PostgreSQL pole table (wall clock, and per CPU-second
          of the server backend: the machine is shared, that figure is what one free core sustains),
          also counting the set-based build of the hourly rollup (``service.store.rollup.rebuild_hourly``) that
          a COPY needs afterwards; and, as a peer measured in the same run, a plain psycopg
          ``executemany`` INSERT of the same rows.
  queries (PostgreSQL, over ``--rows`` pole rows of ``--machines`` machines x 2 points x 2 modes
          spread over 7 days), p50/p95 in ms over ``--repeat`` runs, each through the repository
          function the API calls: one machine over 7 days (hourly trend, and the first 1000-row page
          of raw history), the fleet over the last hour (per-machine summary, and the first page of
          raw poles), and the machines whose mode-1 zeta fell below 0.02 in the last 24 h.
          ``pg_queries_gc_frozen``: the same after ``gc.freeze()`` (see ``time_queries_frozen``).
Targets (issue #6): >= 50k rows/s into PostgreSQL; p95 < 100 ms for the queries.

The database is a fresh ``pw_bench_<random>`` on the server of ``--pg-url`` (default
POLEWATCH_BENCH_PG_URL, then POLEWATCH_TEST_PG_URL, then postgres@127.0.0.1:5432), dropped at the
end unless ``--keep``. Not part of the test suite.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sqlalchemy import create_engine, text  # noqa: E402
from sqlalchemy.engine import make_url  # noqa: E402

from schemas.poles import Pole, PoleFrame  # noqa: E402
from schemas.wire import TransientState, WindowHeader  # noqa: E402
from service.store import aggregates, queries, writes  # noqa: E402
from service.store.db import init_db, make_engine, session_factory  # noqa: E402
from service.store.machines import list_machines  # noqa: E402
from service.store.partitions import ensure_pole_partitions  # noqa: E402
from service.store.rollup import rebuild_hourly  # noqa: E402

DAY_NS = 86_400 * 1_000_000_000
T_END = 1_800_000_000 * 1_000_000_000  # 2027-01-15T08:00:00Z
POLE_COLS = ["id", "window_id", "machine_id", "point_id", "t_ns", "speed_rpm", "ok", "channel", "mode", "f_hz", "zeta",
             "re", "im", "f_sd", "zeta_sd", "harmonic", "cov_z_rr", "cov_z_ri", "cov_z_ii", "cov_fz_ff", "cov_fz_fz",
             "cov_fz_zz"]
PG_TYPES = {"id": ">i8", "window_id": ">i8", "machine_id": ">i4", "point_id": ">i4", "t_ns": ">i8", "ok": "u1",
            "channel": "S1", "mode": ">i4", "harmonic": ">i4"}  # the rest float8


# ---------------------------------------------------------------------------------------------- helpers


def admin_url(arg: str | None) -> str:
    return (arg or os.environ.get("POLEWATCH_BENCH_PG_URL") or os.environ.get("POLEWATCH_TEST_PG_URL")
            or "postgresql+psycopg://postgres@127.0.0.1:5432/postgres")


def create_db(server: str) -> str:
    name = f"pw_bench_{uuid.uuid4().hex[:10]}"
    eng = create_engine(server, isolation_level="AUTOCOMMIT")
    with eng.connect() as c:
        c.execute(text(f'CREATE DATABASE "{name}"'))
    eng.dispose()
    return make_url(server).set(database=name).render_as_string(hide_password=False)


def drop_db(server: str, url: str) -> None:
    eng = create_engine(server, isolation_level="AUTOCOMMIT")
    with eng.connect() as c:
        c.execute(text(f'DROP DATABASE IF EXISTS "{make_url(url).database}" WITH (FORCE)'))
    eng.dispose()


def pct(xs: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs), q))


def make_windows(n: int, machine: str, rng: np.random.Generator) -> list[tuple[WindowHeader, list[PoleFrame]]]:
    """n one-second windows, 2 channels x 4 poles each (8 pole rows per window)."""
    out = []
    cov = [[1e-6, 0.0], [0.0, 1e-6]]
    for seq in range(n):
        t0 = T_END - DAY_NS + seq * 1_000_000_000
        h = WindowHeader(site="bench", machine=machine, point="p1", seq=seq, t0_ns=t0, fs=1000.0, n=1000,
                         channels=["x", "y"], units=["m", "m"], speed_rpm=3000.0, state=TransientState.steady)
        frames = []
        for ch in ("x", "y"):
            poles = [Pole(mode=k, f_hz=40.0 * k + rng.normal(0, 0.1), zeta=0.05 + rng.normal(0, 0.002), re=0.9,
                          im=0.2, f_sd=0.1, zeta_sd=0.005, cov_z=cov, cov_fz=[[0.01, 0.0], [0.0, 2.5e-5]])
                     for k in range(1, 5)]
            frames.append(PoleFrame(site="bench", machine=machine, point="p1", channel=ch, seq=seq, t0_ns=t0,
                                    t1_ns=t0 + 1_000_000_000, speed_rpm=3000.0, order=8, poles=poles))
        out.append((h, frames))
    return out


def ingest_rate(url: str, windows, batch: int) -> float:
    """Pole rows/s on a fresh schema: ``save_window`` + commit per window (batch 1, the worker's
    steady state), or ``save_windows`` of ``batch`` windows per transaction (a backlog)."""
    eng = make_engine(url)
    init_db(eng)
    session = session_factory(eng)
    rows = sum(len(fr.poles) for _, frames in windows for fr in frames)
    t = time.perf_counter()
    with session() as s:
        if batch == 1:
            for h, frames in windows:
                writes.save_window(s, h, frames)
                s.commit()
        else:
            for i in range(0, len(windows), batch):
                writes.save_windows(s, windows[i : i + batch])
                s.commit()
    dt = time.perf_counter() - t
    eng.dispose()
    return rows / dt


# ---------------------------------------------------------------------------------------------- bulk data


def layout(rows: int, machines: int) -> tuple[int, int]:
    """(ticks, interval_ns): every tick each machine x 2 points writes 2 mode rows, over 7 days."""
    per_tick = machines * 2 * 2
    ticks = max(1, rows // per_tick)
    return ticks, (7 * DAY_NS) // ticks


def chunk_rows(start_tick: int, n_ticks: int, machines: int, interval: int, first_id: int,
               rng: np.random.Generator, low_machines: int) -> np.ndarray:
    """Structured array of COPY-binary rows for ticks [start_tick, start_tick + n_ticks)."""
    fields = [("ncols", ">i2")]
    for c in POLE_COLS:
        fields += [(f"l_{c}", ">i4"), (c, PG_TYPES.get(c, ">f8"))]
    per_tick = machines * 4
    n = n_ticks * per_tick
    a = np.empty(n, dtype=np.dtype(fields))
    a["ncols"] = len(POLE_COLS)
    for c in POLE_COLS:
        a[f"l_{c}"] = np.dtype(PG_TYPES.get(c, ">f8")).itemsize
    tick = start_tick + np.repeat(np.arange(n_ticks), per_tick)
    slot = np.tile(np.arange(per_tick), n_ticks)
    machine = slot // 4
    point = (slot // 2) % 2
    mode = slot % 2 + 1
    t_ns = T_END - 7 * DAY_NS + tick.astype(np.int64) * interval + machine.astype(np.int64) * 1_000_000
    a["id"] = first_id + np.arange(n)
    a["window_id"] = tick * machines * 2 + machine * 2 + point
    a["machine_id"] = machine + 1
    a["point_id"] = machine * 2 + point + 1
    a["t_ns"] = t_ns
    a["speed_rpm"] = 3000.0 + rng.normal(0, 50, n)
    a["ok"] = 1
    a["channel"] = b"x"
    a["mode"] = mode
    f = np.where(mode == 1, 44.0, 121.0) + rng.normal(0, 0.2, n)
    zeta = np.where(mode == 1, 0.05, 0.03) + rng.normal(0, 0.003, n)
    # A few machines lose mode-1 damping during the last day (what the zeta query must find).
    age = (T_END - t_ns) / DAY_NS
    sick = (machine < low_machines) & (mode == 1) & (age < 1.0)
    zeta = np.where(sick, 0.05 - 0.04 * (1.0 - age), zeta)
    a["f_hz"], a["zeta"] = f, zeta
    a["re"], a["im"] = 0.9, 0.25
    a["f_sd"], a["zeta_sd"] = 0.2, 0.003
    a["harmonic"] = 0
    a["cov_z_rr"], a["cov_z_ri"], a["cov_z_ii"] = 1e-6, 0.0, 1e-6
    a["cov_fz_ff"], a["cov_fz_fz"], a["cov_fz_zz"] = 0.04, 0.0, 9e-6
    return a


def backend_cpu_s(pid: int) -> float:
    """User + system CPU seconds of a local PostgreSQL backend (from /proc; NaN if not readable)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def bulk_load(url: str, rows: int, machines: int, rng: np.random.Generator,
              low_machines: int) -> tuple[int, float, float]:
    """COPY (binary) ``rows`` pole rows into a migrated, partitioned, indexed table;
    (rows, wall seconds, server backend CPU seconds)."""
    import psycopg

    eng = make_engine(url)
    init_db(eng)
    with session_factory(eng)() as s:
        for mi in range(machines):
            for p in ("p1", "p2"):
                writes.ensure_point(s, "fleet", f"m{mi:04d}", p)
        ticks, interval = layout(rows, machines)
        ensure_pole_partitions(s, range(T_END - 7 * DAY_NS, T_END + interval, DAY_NS))
        s.commit()
    eng.dispose()
    dsn = make_url(url).set(drivername="postgresql").render_as_string(hide_password=False)
    ticks_per_chunk = max(1, 400_000 // (machines * 4))
    loaded = 0
    with psycopg.connect(dsn) as conn:
        backend = conn.execute("SELECT pg_backend_pid()").fetchone()[0]
        conn.commit()
        cpu0, t = backend_cpu_s(backend), time.perf_counter()
        with conn.cursor() as cur:
            with cur.copy(f"COPY poles ({', '.join(POLE_COLS)}) FROM STDIN (FORMAT BINARY)") as cp:
                cp.write(b"PGCOPY\n\xff\r\n\x00" + (0).to_bytes(4, "big") + (0).to_bytes(4, "big"))
                for start in range(0, ticks, ticks_per_chunk):
                    n_t = min(ticks_per_chunk, ticks - start)
                    chunk = chunk_rows(start, n_t, machines, interval, loaded + 1, rng, low_machines)
                    cp.write(chunk.tobytes())
                    loaded += len(chunk)
                cp.write((-1).to_bytes(2, "big", signed=True))
        conn.commit()
        dt = time.perf_counter() - t
        cpu = backend_cpu_s(backend) - cpu0
    with psycopg.connect(dsn, autocommit=True) as conn:
        conn.execute("SELECT setval(pg_get_serial_sequence('poles', 'id'), %s)", (loaded,))
    # COPY goes around save_windows, so the hourly rollup is built afterwards, set-based, in one pass
    # (the worker's ingest maintains it row by row); timed as part of the bulk load.
    eng = make_engine(url)
    with session_factory(eng)() as s:
        backend = s.execute(text("SELECT pg_backend_pid()")).scalar_one()
        cpu0, t = backend_cpu_s(backend), time.perf_counter()
        rebuild_hourly(s)
        s.commit()
        rollup_dt, rollup_cpu = time.perf_counter() - t, backend_cpu_s(backend) - cpu0
    eng.dispose()
    with psycopg.connect(dsn, autocommit=True) as conn:
        conn.execute("VACUUM (ANALYZE) poles")  # visibility map for index-only scans, planner stats
        conn.execute("VACUUM (ANALYZE) pole_hourly")
    return loaded, dt, cpu, rollup_dt, rollup_cpu


def copy_small(url: str, n: int, rng: np.random.Generator) -> float:
    """Rows/s of a binary COPY of ``n`` rows into the loaded table, rolled back (same size as the peer)."""
    import psycopg

    dsn = make_url(url).set(drivername="postgresql").render_as_string(hide_password=False)
    a = chunk_rows(0, max(1, n // 4), 1, 1_000_000_000, 60_000_000_000, rng, 0)
    t = time.perf_counter()
    with psycopg.connect(dsn) as conn:
        with conn.cursor() as cur, cur.copy(f"COPY poles ({', '.join(POLE_COLS)}) FROM STDIN (FORMAT BINARY)") as cp:
            cp.write(b"PGCOPY\n\xff\r\n\x00" + bytes(8) + a.tobytes() + (-1).to_bytes(2, "big", signed=True))
        dt = time.perf_counter() - t
        conn.rollback()
    return len(a) / dt


def peer_executemany(url: str, n: int, rng: np.random.Generator) -> float:
    """Rows/s of a plain psycopg executemany INSERT into the same pole table (the peer)."""
    import psycopg

    dsn = make_url(url).set(drivername="postgresql").render_as_string(hide_password=False)
    a = chunk_rows(0, max(1, n // 4), 1, 1_000_000_000, 50_000_000_000, rng, 0)
    cols = [c for c in POLE_COLS if c != "id"]
    data = [tuple(bool(r["ok"]) if c == "ok" else r[c].decode() if c == "channel" else r[c].item() for c in cols)
            for r in a]
    sql = f"INSERT INTO poles ({', '.join(cols)}) VALUES ({', '.join(['%s'] * len(cols))})"
    t = time.perf_counter()
    with psycopg.connect(dsn) as conn:
        with conn.cursor() as cur:
            cur.executemany(sql, data)
        conn.rollback()  # keep the query data set as loaded
    return len(data) / (time.perf_counter() - t)


# ---------------------------------------------------------------------------------------------- queries


def time_queries(url: str, machines: int, repeat: int, rng: np.random.Generator) -> dict:
    eng = make_engine(url)
    session = session_factory(eng)
    week, hour, day = T_END - 7 * DAY_NS, T_END - DAY_NS // 24, T_END - DAY_NS
    with session() as s:
        ids = [r.id for r in list_machines(s, site="fleet")]
    calls = {
        "machine_7d_trend_1h": lambda s, mid: aggregates.pole_trend(s, mid, t_from=week, t_to=T_END + 1, bucket_s=3600),
        "machine_7d_first_page": lambda s, mid: queries.pole_history(s, mid, t_from=week, mode=1, limit=1000),
        "fleet_1h_summary": lambda s, mid: aggregates.fleet_aggregates(s, queries.PoleFilter(t_from=hour,
                                                                                              ok_only=True)),
        "fleet_1h_first_page": lambda s, mid: queries.fleet_poles(s, t_from=hour, limit=1000),
        "zeta_below_0.02_24h": lambda s, mid: aggregates.machines_zeta_below(s, zeta_max=0.02, mode=1, t_from=day),
    }
    out = {}
    checks = {}
    with session() as s:
        backend = s.execute(text("SELECT pg_backend_pid()")).scalar_one()
        for name, fn in calls.items():
            fn(s, ids[0])  # warm the connection and plan cache
            times = []
            c0, b0 = time.process_time(), backend_cpu_s(backend)
            for _ in range(repeat):
                mid = int(rng.choice(ids))
                t = time.perf_counter()
                res = fn(s, mid)
                times.append((time.perf_counter() - t) * 1e3)
            # CPU of this process + the server backend per query (parallel workers not counted):
            # the latency a free machine would come close to; the wall figures include the load.
            cpu_ms = (time.process_time() - c0 + backend_cpu_s(backend) - b0) * 1e3 / repeat
            out[name] = {"p50_ms": round(pct(times, 50), 2), "p95_ms": round(pct(times, 95), 2),
                         "cpu_ms_mean": round(cpu_ms, 2) if cpu_ms == cpu_ms else None}
            checks[name] = len(res.items) if hasattr(res, "items") else len(res)
    eng.dispose()
    return out, checks


def time_queries_frozen(url: str, machines: int, repeat: int, rng: np.random.Generator) -> dict:
    """The queries again after ``gc.collect(); gc.freeze()``, as a long-running server would do once
    after start-up: a page allocates ~10^4 containers, and the cyclic collector's full passes over
    every object the process holds (modules, numpy, SQLAlchemy) were the p95 tail of the pages
    (measured: page p95 110-180 ms with p50 20-30 ms; with the collector off, p95 ~20 ms)."""
    import gc

    gc.collect()
    gc.freeze()
    try:
        return time_queries(url, machines, repeat, rng)[0]
    finally:
        gc.unfreeze()


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rows", type=int, default=10_000_000, help="pole rows bulk-loaded for the queries")
    ap.add_argument("--machines", type=int, default=100)
    ap.add_argument("--ingest-windows", type=int, default=600, help="windows (8 pole rows each) per ingest run")
    ap.add_argument("--repeat", type=int, default=40, help="runs per query")
    ap.add_argument("--pg-url", default=None, help="server URL (any database) to create the bench database on")
    ap.add_argument("--keep", action="store_true", help="keep the bench databases")
    ap.add_argument("--queries-only", metavar="DB_URL", default=None,
                    help="only time the queries on a database loaded by an earlier --keep run")
    ap.add_argument("--quick", action="store_true", help="smoke run: SQLite ingest of 10 windows only, no PostgreSQL")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    server = admin_url(args.pg_url)
    # The machine is shared: the load average says how much of it this run had.
    result: dict = {"rows": args.rows, "machines": args.machines, "loadavg_start": round(os.getloadavg()[0], 1),
                    "cpus": os.cpu_count()}
    if args.queries_only:
        result["pg_queries"], result["pg_query_result_sizes"] = time_queries(args.queries_only, args.machines,
                                                                             args.repeat, rng)
        result["pg_queries_gc_frozen"] = time_queries_frozen(args.queries_only, args.machines, args.repeat, rng)
        result["loadavg_end"] = round(os.getloadavg()[0], 1)
        print(json.dumps(result))
        return
    windows = make_windows(10 if args.quick else args.ingest_windows, "m1", rng)
    if args.quick:
        with tempfile.TemporaryDirectory() as tmp:
            for batch in (1, 50):
                name = "save_window_rows_s" if batch == 1 else f"save_windows_rows_s_batch{batch}"
                result[f"sqlite_{name}"] = round(ingest_rate(f"sqlite:///{tmp}/bench{batch}.db", windows, batch))
        print(json.dumps(result | {"quick": True}))
        return
    urls = []
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for batch in (1, 50):
                name = "save_window_rows_s" if batch == 1 else f"save_windows_rows_s_batch{batch}"
                result[f"sqlite_{name}"] = round(ingest_rate(f"sqlite:///{tmp}/bench{batch}.db", windows, batch))
                urls.append(create_db(server))
                result[f"pg_{name}"] = round(ingest_rate(urls[-1], windows, batch))
        urls.append(create_db(server))
        loaded, dt, cpu, rdt, rcpu = bulk_load(urls[-1], args.rows, args.machines, rng,
                                               low_machines=max(1, args.machines // 20))
        result["pg_copy_rows_s"] = round(loaded / dt)
        # Rows per CPU-second of the server backend: what one free core would sustain, load aside.
        result["pg_copy_rows_per_backend_cpu_s"] = round(loaded / cpu) if cpu == cpu and cpu > 0 else None
        result["pg_rollup_build_s"] = round(rdt, 2)
        result["pg_copy_plus_rollup_rows_s"] = round(loaded / (dt + rdt))
        tot = cpu + rcpu
        result["pg_copy_plus_rollup_rows_per_backend_cpu_s"] = round(loaded / tot) if tot == tot and tot > 0 else None
        result["pg_copy_rows"] = loaded
        # Same-size bursts into the loaded table, back to back: COPY against the peer.
        result["pg_peer_executemany_rows_s"] = round(peer_executemany(urls[-1], 20_000, rng))
        result["pg_copy_20k_rows_s"] = round(copy_small(urls[-1], 20_000, rng))
        result["pg_copy_vs_executemany"] = round(result["pg_copy_20k_rows_s"] / result["pg_peer_executemany_rows_s"], 1)
        eng = create_engine(server)
        with eng.connect() as c:
            result["pg_settings"] = {k: c.execute(text(f"SHOW {k}")).scalar_one() for k in
                                     ("server_version", "shared_buffers", "max_wal_size", "work_mem",
                                      "max_parallel_workers_per_gather")}
        eng.dispose()
        q, checks = time_queries(urls[-1], args.machines, args.repeat, rng)
        result["pg_queries"] = q
        result["pg_query_result_sizes"] = checks
        result["pg_queries_gc_frozen"] = qf = time_queries_frozen(urls[-1], args.machines, args.repeat, rng)
        result["targets_met"] = {
            "pg_ingest_50k_rows_s": result["pg_copy_rows_s"] >= 50_000,
            "pg_p95_under_100ms": all(v["p95_ms"] < 100 for v in q.values()),
            "pg_p95_under_100ms_gc_frozen": all(v["p95_ms"] < 100 for v in qf.values()),
        }
    finally:
        if args.keep:
            print(f"kept: {' '.join(urls)}", file=sys.stderr)
        else:
            for u in urls:
                drop_db(server, u)
    result["loadavg_end"] = round(os.getloadavg()[0], 1)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
