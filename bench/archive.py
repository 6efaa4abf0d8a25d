"""Transient archive benchmark (issue #16): samples archived per second and bytes per stored second
against raw float32, in the same run, on SQLite and PostgreSQL.

    .venv/bin/python bench/archive.py                       # 100 machines x a 10 s startup, both databases
    .venv/bin/python bench/archive.py --machines 200 --db sqlite
    .venv/bin/python bench/archive.py --quick               # smoke run: 2 machines x 3 windows, SQLite

The load: a simulated FE-rotor startup (``service.physics.simulate_run``, 2 % probe noise) cut by the
edge pipeline (:class:`edge.pipeline.Frontend`: x, y [m] and the keyphasor angle [rad], 512 samples
at 512 Hz a window, state ``startup`` with a run id), the same run for each of M machines. Every
window is a transient's, so every one is archived: the worst case for the hot path.

1. ``codec``: the codec alone (:mod:`service.store.archive_codec`) over every window: samples
   (channels x n) encoded and decoded per CPU second, and the stored bytes per second of signal
   against raw float32 (channels x fs x 4 B/s), with the other codec (zlib after the same delta
   and shuffle) and zlib alone for comparison;
2. per database, the worker (``Worker.process_batch``, batched sink, batches of ``--batch``) over
   the same frames on two fresh databases, archive off and on, alternated ``--repeats`` times:
   CPU ms per window each way (this process; PostgreSQL's server CPU not in it) and the difference,
   samples archived per wall second with the archive on, and what the database holds: stored
   bytes per second of signal (``length(data)``) against raw float32, and every window's samples
   read back bit-identical.

One JSON line on stdout. The machine is shared: quote the on/off ratio of one run, not the
absolute rates. Not part of the test suite (tests/bench/test_quick.py smoke-runs ``--quick``).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
import zlib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import numpy as np  # noqa: E402
from cluster import drop_database, fresh_database  # noqa: E402

from schemas.wire import WindowHeader, encode_window  # noqa: E402

FS, SIZE = 512.0, 512


def startup_windows(seconds: float) -> list[tuple[dict, np.ndarray]]:
    """(header fields but site/machine/point/seq, float32 samples) of a simulated startup."""
    from edge.pipeline import Frontend
    from edge.sources.base import Chunk
    from service.physics import simulate_run

    rec = simulate_run(profile="startup", duration=seconds, fs=FS, seed=1, noise=0.02, rpm_max=3000.0)
    fe = Frontend(FS, machine="m", start_ns=1_800_000_000_000_000_000, size=SIZE)
    drafts = []
    for i in range(0, rec.x.size, SIZE):
        sl = slice(i, i + SIZE)
        drafts += fe.feed(Chunk(np.asarray(rec.x[sl], float), np.asarray(rec.y[sl], float), np.asarray(rec.key[sl], float)))
    drafts += fe.flush()
    return [(d.wire_fields(), d.samples.astype("<f4")) for d in drafts]


def frames(machines: int, windows: list[tuple[dict, np.ndarray]]) -> list[bytes]:
    out = []
    for seq, (fields, x) in enumerate(windows):  # time order: all machines' window seq, then seq + 1
        for i in range(machines):
            run_id = fields["run_id"].replace("m:", f"m{i:04d}:", 1) if fields["run_id"] else None
            h = WindowHeader(site="site-a", machine=f"m{i:04d}", point="p1", seq=seq, **{**fields, "run_id": run_id})
            out.append(encode_window(h, x))
    return out


def _alternative(blocks: list[np.ndarray], fn) -> dict:
    raw = sum(b.nbytes for b in blocks)
    c = time.process_time()
    size = sum(len(fn(b)) for b in blocks)
    return {"ratio": round(size / raw, 4), "encode_ms_per_window": round((time.process_time() - c) / len(blocks) * 1e3, 4)}


def codec_figures(blocks: list[np.ndarray]) -> dict:
    from service.store.archive_codec import CODEC, CODECS, decode, encode

    samples = sum(b.size for b in blocks)
    raw = sum(b.nbytes for b in blocks)
    c = time.process_time()
    enc = [encode(b) for b in blocks]
    t_enc = time.process_time() - c
    c = time.process_time()
    for b, e in zip(blocks, enc):
        assert decode(e, *b.shape).tobytes() == b.tobytes()
    t_dec = time.process_time() - c
    stored = sum(len(e) for e in enc)
    others = {c: _alternative(blocks, lambda b, c=c: encode(b, c)) for c in CODECS if c != CODEC}
    others["zlib6 alone"] = _alternative(blocks, lambda b: zlib.compress(b.tobytes(), 6))
    per_s = blocks[0].shape[0] * FS * 4  # raw float32 bytes per second of signal
    return {"codec": CODEC, "windows": len(blocks), "samples": samples,
            "encode_samples_per_cpu_s": round(samples / t_enc), "decode_samples_per_cpu_s": round(samples / t_dec),
            "encode_ms_per_window": round(t_enc / len(blocks) * 1e3, 4),
            "raw_bytes_per_s": per_s, "stored_bytes_per_s": round(per_s * stored / raw, 1),
            "ratio": round(stored / raw, 4), "alternatives": others}


def run_worker(db_url: str, data: list[bytes], archive: bool, batch: int) -> dict:
    from sqlalchemy import func, select

    from schemas.wire import decode_window
    from service.ident import IdentConfig
    from service.store import models
    from service.store.archive import window_samples
    from service.store.db import init_db, make_engine, session_factory
    from service.store.partitions import forget_partitions
    from service.worker import Worker, worker_path

    class NullBus:
        class _P:
            def put(self, payload) -> None:
                pass

        def declare_publisher(self, key, **_):
            return self._P()

    forget_partitions()
    engine = make_engine(db_url)
    init_db(engine)
    sf = session_factory(engine)
    w = Worker(NullBus(), ident=IdentConfig(order=2, harmonics=2, forgetting=0.99), batch_size=batch,
               **worker_path("fast", sf, archive))
    w.pipeline.warm_up()
    t, c = time.perf_counter(), time.process_time()
    for i in range(0, len(data), batch):
        w.process_batch(data[i:i + batch])
    dt, dc = time.perf_counter() - t, time.process_time() - c
    out = {"cpu_ms_per_window": round(dc / len(data) * 1e3, 4), "ms_per_window": round(dt / len(data) * 1e3, 4),
           "stored": w.stats.stored, "failed": w.stats.failed}
    with sf() as s:
        out["archived"] = int(s.scalar(select(func.count()).select_from(models.WindowSamples)))
        if archive:
            raw, stored = s.execute(select(func.sum(models.WindowSamples.raw_bytes),
                                           func.sum(func.length(models.WindowSamples.data)))).one()
            out["db_ratio"] = round(stored / raw, 4)
            out["samples_archived_per_s"] = round(raw / 4 / dt)
            sent = {}
            for f in data:
                h, x = decode_window(f)
                sent[(h.machine, h.seq)] = x.tobytes()
            ids = s.execute(select(models.Window.id, models.Window.seq, models.Machine.name)
                            .join(models.Point, models.Point.id == models.Window.point_id)
                            .join(models.Machine, models.Machine.id == models.Point.machine_id)).all()
            out["bit_identical"] = all(window_samples(s, wid).samples.tobytes() == sent[(mach, seq)]
                                       for wid, seq, mach in ids)
    engine.dispose()
    return out


def one_db(db: str, data: list[bytes], args) -> dict:
    runs: dict[str, list[dict]] = {"off": [], "on": []}
    for _ in range(args.repeats):
        for mode in ("off", "on"):  # alternated: the machine's load hits both alike
            if db == "sqlite":
                with tempfile.TemporaryDirectory(prefix="pw-bench-archive-") as tmp:
                    runs[mode].append(run_worker(f"sqlite:///{tmp}/pw.db", data, mode == "on", args.batch))
            else:
                url = fresh_database(args.pg_url)
                try:
                    runs[mode].append(run_worker(url, data, mode == "on", args.batch))
                finally:
                    drop_database(url, args.pg_url)
            print(db, mode, json.dumps(runs[mode][-1]), file=sys.stderr)
    med = {k: statistics.median(r["cpu_ms_per_window"] for r in v) for k, v in runs.items()}
    last_on = runs["on"][-1]
    raw_per_s = 3 * FS * 4
    return {"windows": len(data), "cpu_ms_per_window_off": med["off"], "cpu_ms_per_window_on": med["on"],
            "archive_cpu_ms_per_window": round(med["on"] - med["off"], 4),
            "samples_archived_per_s": statistics.median(r["samples_archived_per_s"] for r in runs["on"]),
            "raw_bytes_per_s": raw_per_s, "stored_bytes_per_s": round(raw_per_s * last_on["db_ratio"], 1),
            "ratio": last_on["db_ratio"], "stored": last_on["stored"], "archived": last_on["archived"],
            "archived_off": runs["off"][-1]["archived"], "failed": last_on["failed"],
            "bit_identical": all(r["bit_identical"] for r in runs["on"])}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--machines", type=int, default=100)
    ap.add_argument("--seconds", type=float, default=10.0, help="length of the simulated startup [s]")
    ap.add_argument("--batch", type=int, default=64, help="frames per process_batch call")
    ap.add_argument("--repeats", type=int, default=3, help="off/on alternations per database (median quoted)")
    ap.add_argument("--db", default="sqlite,postgresql", help="comma-separated: sqlite, postgresql")
    ap.add_argument("--pg-url", default=os.environ.get("POLEWATCH_TEST_PG_URL",
                                                       "postgresql+psycopg://postgres@127.0.0.1:5432/postgres"))
    ap.add_argument("--quick", action="store_true", help="smoke run: 2 machines x 3 windows, SQLite, once")
    args = ap.parse_args()
    if args.quick:
        args.machines, args.seconds, args.db, args.repeats = 2, 3.0, "sqlite", 1
    windows = startup_windows(args.seconds)
    data = frames(args.machines, windows)
    out: dict = {"machines": args.machines, "windows": len(data), "fs_hz": FS, "window_samples": SIZE,
                 "channels": 3, "codec": codec_figures([x for _, x in windows] * max(1, 200 // len(windows)))}
    for db in args.db.split(","):
        out[db] = one_db(db, data, args)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
