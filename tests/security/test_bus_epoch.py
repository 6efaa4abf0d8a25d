"""Edge incarnation and bounded ingest (issue #18): a new buffer file loses nothing, stored windows
migrate to epoch 0, and 15 MiB frames neither grow the worker past its byte budget nor stall
other edges."""
from __future__ import annotations

import resource
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import select, text

from edge.buffer import Buffer
from schemas import keys
from schemas.wire import WindowHeader
from service.store import models
from service.store.db import init_db, make_engine, session_factory
from service.store.repository import save_windows

from .busrig import Rig, drain, fields, frame, samples, wait_until

try:
    from pgfixture import fresh_pg_database, pg_server_url
except ImportError:  # --import-mode=importlib: tests/ is not on sys.path
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from pgfixture import fresh_pg_database, pg_server_url  # noqa: F401 (fixtures)


@pytest.fixture
def rig(tmp_path, request):
    r = Rig(tmp_path, **getattr(request, "param", {}))
    yield r
    r.close()


def test_an_edge_restarted_with_a_new_buffer_file_loses_nothing(rig, tmp_path):
    rig.start_worker()
    first = Buffer(tmp_path / "edge-1.sqlite")
    edge = rig.edge("s", "m", buffer=first)
    time.sleep(0.5)
    for seq in range(20):
        edge.publish("p1", fields(seq), samples(seed=seq))
    assert drain(edge)
    edge.close()
    rig.publishers.remove(edge)
    first.close()
    again = Buffer(tmp_path / "edge-1.sqlite")  # the same file: the same incarnation, seqs go on
    assert again.epoch == first.epoch and again.next_seq("p1") == 20
    again.close()
    second = Buffer(tmp_path / "edge-2.sqlite")  # lost the file: a new one, seqs from 0 again
    assert second.epoch not in (0, first.epoch)
    edge2 = rig.edge("s", "m", buffer=second)
    time.sleep(0.5)
    for seq in range(20):
        assert edge2.publish("p1", fields(100 + seq), samples(seed=100 + seq)) == seq
    assert drain(edge2), edge2.stats
    assert rig.windows_of("m") == 40
    with rig.sf() as s:
        epochs = sorted(set(s.scalars(select(models.Window.epoch))))
    assert epochs == sorted([first.epoch, second.epoch])
    assert rig.worker.stats.duplicates == 0


def test_frames_without_an_epoch_keep_working(rig):
    w = rig.start_worker()
    legacy = frame("s", "old", "p1", 0)  # epoch 0: what an edge from before epochs sends
    assert b'"epoch"' in legacy
    raw = legacy.replace(b',"epoch":0', b"")  # and without the field at all
    import struct
    raw = raw[:4] + struct.pack("<I", struct.unpack_from("<I", legacy, 4)[0] - len(b',"epoch":0')) + raw[8:]
    assert w.process_batch([raw, frame("s", "old", "p1", 0, epoch=5)]) == [True, True]
    assert w.process_batch([raw]) == [False]


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_migration_0008_keeps_stored_windows_as_epoch_0(tmp_path, backend, request):
    if backend == "postgresql":
        url = request.getfixturevalue("fresh_pg_database")
    else:
        url = f"sqlite:///{tmp_path / 'old.db'}"
    engine = make_engine(url)
    init_db(engine, "0006")
    with engine.begin() as c:
        c.execute(text("INSERT INTO sites (id, name) VALUES (1, 's')"))
        c.execute(text("INSERT INTO machines (id, site_id, name) VALUES (1, 1, 'm')"))
        c.execute(text("INSERT INTO points (id, machine_id, name) VALUES (1, 1, 'p1')"))
        c.execute(text("INSERT INTO windows (point_id, seq, t0_ns, t1_ns, speed_rpm, state, quality, ok) "
                       "VALUES (1, 0, 1, 2, 0, 'steady', '[]', true)"))
    init_db(engine)
    sf = session_factory(engine)
    h = WindowHeader(site="s", machine="m", point="p1", seq=0, **fields(0))
    with sf() as s:
        assert s.execute(select(models.Window.epoch)).scalars().all() == [0]
        assert save_windows(s, [(h, []), (h.model_copy(update={"epoch": 9}), [])]) == [False, True]
        s.commit()
    engine.dispose()


def _rss_mib() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) / 1024


BUDGET = 16 * 1024 * 1024


@pytest.mark.parametrize("count,near_count", [(20, 1), pytest.param(60, 8, marks=pytest.mark.slow)])
@pytest.mark.parametrize("rig", [dict(queue_bytes=BUDGET, max_frame_bytes=4 * 1024 * 1024, wait_s=0.2)], indirect=True)
def test_big_frames_stay_under_the_byte_budget_and_other_edges_flow(rig, count, near_count):
    w = rig.start_worker()
    good = rig.edge("s", "good")
    attacker = rig.session()
    rss0 = _rss_mib()
    rng = np.random.default_rng(0)
    huge = frame("s", "big", "p1", 0, n=1_966_080, data=rng.standard_normal((2, 1_966_080)))  # 2 x 1 966 080 float32 = 15 MiB
    near = frame("s", "big", "p2", 0, n=480_000, data=rng.standard_normal((2, 480_000)))  # 3.7 MiB: under the frame limit
    big_pub = rig.raw_publisher(attacker, keys.window_key("s", "big", "p1"), matched=True)
    near_pub = rig.raw_publisher(attacker, keys.window_key("s", "big", "p2"), matched=True)
    stop = threading.Event()

    def flood():  # each near-limit frame is admitted and identified (2 x 480 000 samples): a few will do
        for i in range(count):
            big_pub.put(huge)
            if i < near_count:
                near_pub.put(near)

    th = threading.Thread(target=flood, daemon=True)
    th.start()
    for seq in range(30):
        good.publish("p1", fields(seq), samples(seed=seq))
        time.sleep(0.02)
    assert drain(good, 60), good.stats
    th.join(120)
    stop.set()
    assert wait_until(lambda: w.admission.stats.oversize == count, 60), w.admission.stats
    assert w.wait_idle(60)
    st = w.admission.stats
    assert st.peak_queued_bytes <= BUDGET, st
    assert rig.windows_of("good") == 30
    rss = _rss_mib() - rss0
    print(f"RSS growth {rss:.0f} MiB, peak queued {st.peak_queued_bytes / 2**20:.1f} MiB, {st.as_dict()}")


def _proc_rss_mib(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise AssertionError(f"no VmRSS for {pid}")


def _last_admission(log) -> dict:
    import ast

    lines = [ln for ln in log.read_text(errors="replace").splitlines() if " admission {" in ln]
    return ast.literal_eval(lines[-1].split(" admission ", 1)[1]) if lines else {}


def test_a_worker_process_stays_bounded_under_60_frames_of_15_mib(tmp_path):
    """The issue's figure: 60 frames of 15 MiB took the worker from 0.4 to 3.6 GiB. Here a real
    `polewatch worker` process (client of the loopback hub) gets them; its RSS and the byte
    counters are read from outside."""
    import os
    import subprocess
    import sys

    rig = Rig(tmp_path)
    log = tmp_path / "worker.log"
    pythonpath = os.pathsep.join([str(Path(__file__).resolve().parents[2]), os.environ.get("PYTHONPATH", "")])
    env = {**os.environ, "PYTHONPATH": pythonpath}
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, "-m", "polewatch.cli", "worker", "--mode", "client", "--connect", rig.endpoint,
                                 "--db", f"sqlite:///{tmp_path / 'w.db'}", "--register", "auto", "--queue-mb", "16",
                                 "--max-frame-kb", "4096", "--order", "2", "--harmonics", "0"], stdout=out, stderr=out, env=env)
    try:
        assert wait_until(lambda: "worker serving" in log.read_text(errors="replace"), 120), log.read_text()
        good = rig.edge("s", "good")
        attacker = rig.session()
        time.sleep(0.5)
        for seq in range(10):
            good.publish("p1", fields(seq), samples(seed=seq))
        assert drain(good, 60), good.stats
        rss0 = _proc_rss_mib(proc.pid)
        huge = frame("s", "big", "p1", 0, n=1_966_080, data=np.random.default_rng(0).standard_normal((2, 1_966_080)))
        pub = rig.raw_publisher(attacker, keys.window_key("s", "big", "p1"))
        peak = rss0

        def flood():
            for _ in range(60):
                pub.put(huge)

        th = threading.Thread(target=flood, daemon=True)
        th.start()
        for seq in range(10, 40):  # the other edge keeps publishing meanwhile
            good.publish("p1", fields(seq), samples(seed=seq))
            peak = max(peak, _proc_rss_mib(proc.pid))
            time.sleep(0.05)
        th.join(120)
        assert drain(good, 60), good.stats
        assert wait_until(lambda: _last_admission(log).get("oversize") == 60, 30), _last_admission(log)
        peak = max(peak, _proc_rss_mib(proc.pid))
        st = _last_admission(log)
        print(f"worker RSS {rss0:.0f} MiB before, peak {peak:.0f} MiB while 60 x 15 MiB arrived; {st}")
        assert st["peak_queued_bytes"] <= 16 * 2**20
        assert peak - rss0 < 256, (rss0, peak)  # was +3200 MiB
    finally:
        proc.terminate()
        proc.wait(30)
        rig.close()


def test_a_buffer_file_from_before_epochs_keeps_its_windows_and_numbering(tmp_path):
    import sqlite3

    from schemas.epoch import frame_digest

    path = tmp_path / "old.sqlite"
    db = sqlite3.connect(path)
    db.executescript("""
        CREATE TABLE frames (point TEXT NOT NULL, seq INTEGER NOT NULL, t0_ns INTEGER NOT NULL, nbytes INTEGER NOT NULL,
            sends INTEGER NOT NULL DEFAULT 0, due_at REAL NOT NULL DEFAULT 0, frame BLOB NOT NULL, PRIMARY KEY (point, seq));
        CREATE TABLE seqs (point TEXT PRIMARY KEY, next_seq INTEGER NOT NULL);""")
    old = [frame("s", "m", "p1", seq) for seq in range(3)]  # epoch 0, as an old edge wrote them
    db.executemany("INSERT INTO frames VALUES ('p1', ?, 0, ?, 1, 0, ?)", [(i, len(f), f) for i, f in enumerate(old)])
    db.execute("INSERT INTO seqs VALUES ('p1', 3)")
    db.commit()
    db.close()
    b = Buffer(path)
    assert b.epoch == 0 and b.frames == 3 and b.next_seq("p1") == 3
    assert b.ack_sent("p1", 0, [0, 1], ["0" * 32, frame_digest(old[1])]) == 1
    assert b.seqs("p1") == [0, 2]
    b.close()
    assert Buffer(path).epoch == 0  # and it stays the file's epoch
