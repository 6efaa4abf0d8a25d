"""`polewatch archive prune` and `polewatch archive stats` on a SQLite store, and the worker's
periodic pruning (:class:`service.worker.archive.Pruner`)."""
from __future__ import annotations

import json

from sqlalchemy import update
from typer.testing import CliRunner

from polewatch.cli import app
from service.store import models as m
from service.store.db import init_db, make_engine, session_factory
from service.worker.archive import Pruner
from tests.store.test_archive_retention import Plant

runner = CliRunner()


def _store(tmp_path):
    url = f"sqlite:///{tmp_path / 'cli.db'}"
    eng = make_engine(url)
    init_db(eng)
    sf = session_factory(eng)
    p = Plant(sf)
    p.add(4, "a", job="done")
    p.add(4, "b", job="queued")
    p.add(4, "c")
    p.add(2, None)
    return url, eng, sf


def test_stats_then_prune_to_a_cap(tmp_path):
    url, eng, _ = _store(tmp_path)
    r = runner.invoke(app, ["archive", "stats", "--db", url])
    assert r.exit_code == 0, r.output
    st = json.loads(r.stdout)
    assert (st["rows"], st["transient_rows"], st["steady_rows"], st["runs"], st["protected_runs"]) == (14, 12, 2, 3, 1)
    assert st["raw_bytes"] == 14 * 2 * 256 * 4 and 0 < st["ratio"] < 1.1
    r = runner.invoke(app, ["archive", "prune", "--db", url, "--max-mb", str(st["stored_bytes"] * 0.5 / 1e6)])
    assert r.exit_code == 0, r.output
    res = json.loads(r.stdout.splitlines()[0])
    assert res["cap_met"] and res["deleted_runs"] == 2 and res["kept_rows"] == 6  # run b (queued) and the steady pair
    eng.dispose()


def test_prune_needs_a_limit_and_warns_when_the_protected_exceed_the_cap(tmp_path):
    url, eng, _ = _store(tmp_path)
    r = runner.invoke(app, ["archive", "prune", "--db", url])
    assert r.exit_code != 0 and "--keep-days and/or --max-mb" in r.output
    r = runner.invoke(app, ["archive", "prune", "--db", url, "--max-mb", "0"])
    assert r.exit_code == 0 and "warning: protected samples" in r.output
    eng.dispose()


def test_the_pruner_prunes_each_round_and_survives_a_failing_one(tmp_path):
    _, eng, sf = _store(tmp_path)
    pr = Pruner(sf, keep_days=None, max_bytes=0, every_s=3600)
    assert pr.run_once().kept_rows == 4  # only the queued run b is left
    with sf() as s:  # b's diagnosis is done: the next round may take it
        s.execute(update(m.DiagnosisJob).values(state="done"))
        s.commit()
    eng.dispose()

    def broken():
        raise RuntimeError("database gone")

    bad = Pruner(broken, keep_days=1, max_bytes=None, every_s=3600).start()
    bad.stop()  # the failed first round was logged; the thread ended cleanly
    assert bad.rounds == 0
    good = Pruner(session_factory(make_engine(f"sqlite:///{tmp_path / 'cli.db'}")), None, 0, 3600).start()
    from tests.helpers.wait import wait_until

    assert wait_until(lambda: good.rounds == 1)
    good.stop()
    assert good.last is not None and good.last.kept_rows == 0
