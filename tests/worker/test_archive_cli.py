"""`polewatch worker` archives by default: a real worker process behind a real router keeps the
samples of a run's windows and of every N-th steady one (``--archive-steady-every``), and its
periodic pruning (``--archive-max-mb 0 --prune-every-s 1``) deletes the steady samples but never
those of the run, which is not closed yet."""
from __future__ import annotations

import time

from sqlalchemy import select

from schemas import keys
from schemas.bus import free_tcp_port, open_session
from service.store import models as m
from service.store.db import make_engine, session_factory
from tests.edge.procs import Proc, wait_for_log
from tests.helpers.wait import wait_until
from tests.worker.test_fast_path import ar2, frame


def test_worker_process_archives_the_run_and_prunes_only_the_unprotected(tmp_path):
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    url = f"sqlite:///{tmp_path / 'pw.db'}"
    router = Proc("router", ["router", "--listen", ep], tmp_path)
    worker = Proc("worker", ["worker", "--connect", ep, "--db", url, "--register", "auto",
                             "--archive-steady-every", "2", "--archive-max-mb", "0", "--prune-every-s", "1"], tmp_path)
    zs = engine = None
    data = ar2(0.05, 1)
    # seqs 0-3 steady (0 and 2 archived, then pruned), 4-7 of a run (archived, kept: the run is open)
    frames = [frame("m1", q, data, run_id="m1:startup:1" if q >= 4 else None) for q in range(8)]
    try:
        router.start()
        assert wait_for_log(router, "listening", 60), router.logs()
        worker.start()
        assert wait_for_log(worker, "worker serving", 180), worker.logs()
        assert "archive transients + 1/2 steady" in worker.logs()
        zs = open_session("client", [], [ep])
        pub = zs.declare_publisher(keys.window_key("s1", "m1", "p1"))
        engine = make_engine(url)
        sf = session_factory(engine)

        def stored() -> int:
            with sf() as s:
                return len(s.scalars(select(m.Window.id)).all())

        deadline = time.monotonic() + 120
        while stored() < 8 and time.monotonic() < deadline:
            # resent until the subscription has reached the router: a resend is acknowledged, not stored twice
            for f in frames:
                pub.put(f)
            wait_until(lambda: stored() >= 8, 1.0)
        assert stored() == 8, worker.logs()
        assert wait_for_log(worker, "archive pruned", 60), worker.logs()

        def archived() -> dict[int, str]:
            with sf() as s:
                return dict(s.execute(select(m.Window.seq, m.WindowSamples.kind)
                                      .join(m.WindowSamples, m.WindowSamples.window_id == m.Window.id)).all())

        assert wait_until(lambda: archived() == {4: "transient", 5: "transient", 6: "transient", 7: "transient"}), \
            archived()
    finally:
        if zs is not None:
            zs.close()
        if engine is not None:
            engine.dispose()
        worker.stop()
        router.stop()
