"""Store: migrations, idempotent writes, concurrent writers, queries against brute force. SQLite and PostgreSQL."""
from __future__ import annotations

import random
import subprocess
import sys
import threading
from datetime import UTC, datetime, timedelta, timezone
from pathlib import Path

import pytest
from alembic import command
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import func, inspect, select, text

from schemas.wire import TransientState
from service.store import models as m
from service.store import repository as repo
from service.store.db import alembic_config, init_db, make_engine, session_factory
from service.store.partitions import WEEK_NS
from service.store.times import ns_to_datetime, to_ns

from .conftest import DT, T0, pole, window

TABLES = {"sites", "machines", "points", "runs", "windows", "poles", "mode_tracks", "alarm_rules", "alarms",
          "alarm_events", "reference_classes", "diagnosis_reports", "api_tokens"}


def test_migrations_create_every_table_and_are_idempotent(engine):
    init_db(engine)  # a second upgrade is a no-op
    names = set(inspect(engine).get_table_names())
    assert TABLES <= names
    head = ScriptDirectory.from_config(alembic_config(engine)).get_current_head()
    with engine.connect() as c:
        assert MigrationContext.configure(c).get_current_revision() == head


def test_downgrade_to_base_and_upgrade_again(engine):
    cfg = alembic_config(engine)
    with engine.begin() as conn:
        cfg.attributes["connection"] = conn
        command.downgrade(cfg, "base")
    assert not TABLES & set(inspect(engine).get_table_names())
    init_db(engine)
    assert TABLES <= set(inspect(engine).get_table_names())


def test_save_window_creates_hierarchy_and_is_idempotent(Session):
    h, frames = window(0, run_id="run-1")
    with Session() as s:
        assert repo.save_window(s, h, frames) is True
        s.commit()
        counts = [s.scalar(select(func.count()).select_from(t)) for t in (m.Window, m.Pole, m.Site, m.Machine, m.Point)]
        assert counts == [1, 2, 1, 1, 1]
        assert repo.save_window(s, h, frames) is False  # duplicate (point, seq)
        s.commit()
        assert [s.scalar(select(func.count()).select_from(t)) for t in (m.Window, m.Pole, m.Site, m.Machine, m.Point)] == counts
        # the same seq on another point is a different window
        h2, f2 = window(0, point="p2")
        assert repo.save_window(s, h2, f2) is True
        s.commit()
        assert s.scalar(select(func.count()).select_from(m.Window)) == 2


def test_stored_pole_round_trips(Session):
    p = pole(3, 51.25, 0.0375)
    h, frames = window(7, speed_rpm=4321.0, quality=["replayed"], poles={"xy": [p]})
    with Session() as s:
        repo.save_window(s, h, frames)
        s.commit()
        mid = repo.find_machine(s, "s1", "m1")
        rec = repo.pole_history(s, mid).items[0]
    assert (rec.mode, rec.channel, rec.point, rec.t_ns, rec.speed_rpm) == (3, "xy", "p1", h.t0_ns, 4321.0)
    assert rec.ok is True  # 'replayed' is informational
    for k in ("f_hz", "zeta", "re", "im", "f_sd", "zeta_sd", "harmonic", "cov_z", "cov_fz"):
        assert getattr(rec, k) == getattr(p, k), k
    assert rec.t == ns_to_datetime(h.t0_ns)


def test_quality_flags_make_window_and_poles_not_ok(Session):
    h, frames = window(1, quality=["clipping"])
    with Session() as s:
        repo.save_window(s, h, frames)
        s.commit()
        w = s.scalars(select(m.Window)).one()
        assert (w.ok, w.quality) == (False, ["clipping"])
        assert not any(s.scalars(select(m.Pole.ok)))
        assert repo.count_windows(s, ok=False) == 1 and repo.count_windows(s, ok=True) == 0


def test_frames_of_another_window_are_refused(Session):
    h, frames = window(1)
    _, other = window(2)
    with Session() as s, pytest.raises(ValueError, match="does not belong"):
        repo.save_window(s, h, other)


def test_run_spans_its_windows(Session):
    with Session() as s:
        for seq, rpm in [(5, 1000.0), (3, 500.0), (9, 2500.0)]:
            h, f = window(seq, run_id="su-1", speed_rpm=rpm, state=TransientState.startup)
            repo.save_window(s, h, f)
        s.commit()
        run = s.scalars(select(m.Run)).one()
        assert (run.t_start_ns, run.t_end_ns) == (T0 + 3 * DT, T0 + 9 * DT + DT)
        assert (run.rpm_min, run.rpm_max, run.state) == (500.0, 2500.0, "startup")
        assert {w.run_id for w in s.scalars(select(m.Window))} == {run.id}


def test_mode_tracks_count_and_average(Session):
    zetas = [0.04, 0.05, 0.06]
    with Session() as s:
        for i, z in enumerate(zetas):
            h, f = window(i, poles={"x": [pole(1, 44.0 + i, z)]})
            repo.save_window(s, h, f)
        s.commit()
        (t,) = repo.mode_tracks(s, repo.find_machine(s, "s1", "m1"))
    assert (t["n"], t["first_t_ns"], t["last_t_ns"]) == (3, T0, T0 + 2 * DT)
    assert t["f_hz_mean"] == pytest.approx(45.0) and t["zeta_mean"] == pytest.approx(0.05)


def _fill(Session, rng: random.Random, n_windows: int = 60):
    """Random windows on 3 machines; returns the list of (machine, point, t_ns, rpm, mode, f, zeta)."""
    truth = []
    with Session() as s:
        for i in range(n_windows):
            machine = f"m{i % 3}"
            point = f"p{i % 2}"
            t0 = T0 + rng.randrange(0, 3600) * DT
            rpm = rng.uniform(0, 6000)
            poles = [pole(1, rng.uniform(40, 50), rng.uniform(0.005, 0.08)), pole(2, rng.uniform(100, 140), 0.03)]
            h, f = window(i, machine=machine, point=point, t0_ns=t0, speed_rpm=rpm, poles={"x": poles})
            repo.save_window(s, h, f)
            truth += [(machine, point, t0, rpm, p.mode, p.f_hz, p.zeta) for p in poles]
        s.commit()
    return truth


def test_pole_history_filters_and_pages_match_brute_force(Session):
    truth = _fill(Session, random.Random(1))
    t_from, t_to = T0 + 600 * DT, T0 + 3000 * DT
    with Session() as s:
        mid = repo.find_machine(s, "s1", "m1")
        expected = sorted((t, f) for (mach, _, t, rpm, mode, f, _) in truth
                          if mach == "m1" and t_from <= t < t_to and 1000 <= rpm <= 5000 and mode == 1)
        got, cursor, pages = [], None, 0
        while True:
            page = repo.pole_history(s, mid, t_from=ns_to_datetime(t_from), t_to=t_to, rpm_min=1000, rpm_max=5000,
                                     mode=1, limit=3, cursor=cursor)
            got += [(r.t_ns, r.f_hz) for r in page.items]
            pages += 1
            cursor = page.next_cursor
            if cursor is None:
                break
        assert got == expected and len(expected) > 3
        assert pages == -(-len(expected) // 3)  # the last page says so itself
        with pytest.raises(ValueError, match="cursor"):
            repo.pole_history(s, mid, cursor="garbage")
        with pytest.raises(ValueError, match="limit"):
            repo.pole_history(s, mid, limit=0)


def test_fleet_queries_match_brute_force(Session):
    truth = _fill(Session, random.Random(2), n_windows=90)
    t_from, t_to = T0 + 1200 * DT, T0 + 2400 * DT
    with Session() as s:
        page = repo.fleet_poles(s, t_from=t_from, t_to=t_to, mode=1, limit=10_000)
        assert sorted((r.t_ns, r.f_hz) for r in page.items) == sorted(
            (t, f) for (_, _, t, _, mode, f, _) in truth if t_from <= t < t_to and mode == 1)
        rows = repo.machines_zeta_below(s, zeta_max=0.02, mode=1, t_from=t_from, t_to=t_to)
        expect: dict[str, list[float]] = {}
        for mach, _, t, _, mode, _, z in truth:
            if mode == 1 and z < 0.02 and t_from <= t < t_to:
                expect.setdefault(mach, []).append(z)
        assert {r.machine: (r.min_zeta, r.n) for r in rows} == {k: (min(v), len(v)) for k, v in expect.items()}
        assert [r.min_zeta for r in rows] == sorted(r.min_zeta for r in rows)
        with pytest.raises(ValueError, match="t_from"):
            repo.fleet_poles(s, t_from=None)


def test_list_machines_and_count_windows(Session):
    _fill(Session, random.Random(3), n_windows=12)
    with Session() as s:
        ms = repo.list_machines(s)
        assert [x.name for x in ms] == ["m0", "m1", "m2"]
        assert all(x.points == ["p0", "p1"] and x.site == "s1" and x.last_t_ns is not None for x in ms)
        assert sum(repo.count_windows(s, machine_id=x.id) for x in ms) == 12
        assert repo.get_machine(s, ms[0].id) == ms[0] and repo.get_machine(s, 10_000) is None
        pid = next(iter(repo.list_points(s, ms[0].id)))
        seqs = [w.seq for w in s.scalars(select(m.Window).where(m.Window.point_id == pid))]
        assert repo.stored_seqs(s, pid, seqs + [999]) == sorted(seqs)


def test_concurrent_writers_store_each_window_once(engine, Session):
    """Four threads race to store the same 30 windows (two points): each lands exactly once."""
    windows = [window(seq, point=f"p{seq % 2}") for seq in range(30)]
    wins: list[bool] = []
    lock = threading.Lock()
    errors: list[BaseException] = []
    barrier = threading.Barrier(4)

    def writer(order: list[int]) -> None:
        try:
            barrier.wait()
            for i in order:
                with Session() as s:
                    new = repo.save_window(s, *windows[i])
                    s.commit()
                with lock:
                    wins.append(new)
        except BaseException as exc:  # noqa: BLE001 (reported by the test thread)
            errors.append(exc)

    orders = [random.Random(k).sample(range(30), 30) for k in range(4)]
    threads = [threading.Thread(target=writer, args=(o,)) for o in orders]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    assert sum(wins) == 30 and len(wins) == 120
    with Session() as s:
        assert s.scalar(select(func.count()).select_from(m.Window)) == 30
        assert s.scalar(select(func.count()).select_from(m.Pole)) == 60
        assert s.scalar(select(func.count()).select_from(m.Point)) == 2
        assert s.scalar(select(func.sum(m.ModeTrack.n))) == 60


@pytest.mark.postgres
def test_postgres_poles_are_partitioned_by_week(fresh_pg_database):
    eng = make_engine(fresh_pg_database)
    init_db(eng)
    Session = session_factory(eng)
    week = (T0 // WEEK_NS) * WEEK_NS
    with Session() as s:
        repo.save_window(s, *window(0, t0_ns=week + 5))
        repo.save_window(s, *window(1, t0_ns=week + WEEK_NS + 5))
        s.commit()
        kind = s.execute(text("SELECT relkind FROM pg_class WHERE oid = 'poles'::regclass")).scalar_one()
        parts = s.execute(text("SELECT DISTINCT tableoid::regclass::text FROM poles ORDER BY 1")).scalars().all()
        stats = s.execute(text("SELECT stxname FROM pg_statistic_ext WHERE stxname LIKE 'poles_w%_machine_point' "
                               "ORDER BY 1")).scalars().all()
    eng.dispose()
    assert kind == "p"
    assert parts == [f"poles_w{T0 // WEEK_NS}", f"poles_w{T0 // WEEK_NS + 1}"]
    assert stats == [f"{p}_machine_point" for p in parts]


def test_sqlite_engine_pragmas(tmp_path):
    eng = make_engine(f"sqlite:///{tmp_path / 'sub' / 'x.db'}")
    with eng.connect() as c:
        assert c.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert c.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
        assert c.exec_driver_sql("PRAGMA busy_timeout").scalar() >= 1000
    eng.dispose()


def test_make_engine_refuses_unknown_urls():
    with pytest.raises(ValueError, match="unsupported"):
        make_engine("mysql://x/y")
    with pytest.raises(ValueError):
        make_engine("")
    assert make_engine("postgresql://u@h/db").url.drivername == "postgresql+psycopg"


def test_utc_datetimes_round_trip_and_naive_is_refused(Session):
    t = datetime(2027, 1, 2, 3, 4, 5, 678901, tzinfo=timezone(timedelta(hours=2)))
    with Session() as s:
        s.add(m.ApiToken(name="a", token_hash="h1", role="viewer", created_at=t))
        s.commit()
        s.expire_all()
        got = s.scalars(select(m.ApiToken.created_at)).one()
        assert got == t and got.tzinfo == UTC
        s.add(m.ApiToken(name="b", token_hash="h2", role="viewer", created_at=datetime(2027, 1, 1)))
        with pytest.raises(Exception, match="naive"):
            s.commit()


def test_api_token_role_is_checked(Session):
    with Session() as s:
        s.add(m.ApiToken(name="a", token_hash="h", role="superuser"))
        with pytest.raises(Exception, match="ck_api_tokens_role|CHECK"):
            s.commit()


def test_to_ns_and_back():
    t = datetime(2027, 1, 15, 8, 0, 0, 123456, tzinfo=UTC)
    assert to_ns(t) == 1_800_000_000_123_456_000  # 2027-01-15T08:00:00Z is 1.8e9 s after the epoch
    assert ns_to_datetime(to_ns(t)) == t
    with pytest.raises(ValueError, match="naive"):
        to_ns(datetime(2027, 1, 1))


def test_trend_and_fleet_aggregates_match_brute_force(Session):
    truth = _fill(Session, random.Random(4), n_windows=90)
    t_from, t_to, width = T0 + 300 * DT, T0 + 3300 * DT, 600 * DT
    with Session() as s:
        mid = repo.find_machine(s, "s1", "m2")
        names = repo.list_points(s, mid)
        got = {(names[r.point_id], r.mode, r.t_ns): (r.n, r.f_hz_mean, r.f_hz_min, r.f_hz_max, r.zeta_mean, r.zeta_min)
               for r in repo.pole_trend(s, mid, t_from=t_from, t_to=t_to, bucket_s=600)}
        groups: dict[tuple, list[tuple[float, float]]] = {}
        for mach, pt, t, _, mode, f, z in truth:
            if mach == "m2" and t_from <= t < t_to:
                groups.setdefault((pt, mode, t_from + (t - t_from) // width * width), []).append((f, z))
        expect = {k: (len(v), sum(f for f, _ in v) / len(v), min(f for f, _ in v), max(f for f, _ in v),
                      sum(z for _, z in v) / len(v), min(z for _, z in v)) for k, v in groups.items()}
        assert got.keys() == expect.keys() and len(got) > 5
        for k in got:
            assert got[k] == pytest.approx(expect[k], rel=1e-12)
        with pytest.raises(ValueError, match="t_from < t_to"):
            repo.pole_trend(s, mid, t_from=t_to, t_to=t_from)

        rows = repo.fleet_aggregates(s, repo.PoleFilter(t_from=t_from, t_to=t_to, modes=[1], ok_only=True))
        agg: dict[str, list[tuple[int, float, float]]] = {}
        for mach, _, t, _, mode, f, z in truth:
            if mode == 1 and t_from <= t < t_to:
                agg.setdefault(mach, []).append((t, f, z))
        assert {r.machine: (r.n, r.last_t_ns, r.zeta_min) for r in rows} == {
            k: (len(v), max(t for t, _, _ in v), min(z for _, _, z in v)) for k, v in agg.items()}
        for r in rows:
            v = agg[r.machine]
            assert r.f_hz_mean == pytest.approx(sum(f for _, f, _ in v) / len(v))
            assert r.zeta_mean == pytest.approx(sum(z for _, _, z in v) / len(v))


def test_save_windows_batch_matches_one_by_one(Session):
    items = [window(seq, point=f"p{seq % 2}", run_id="r") for seq in range(6)]
    with Session() as s:
        assert repo.save_window(s, *items[2]) is True
        s.commit()
        got = repo.save_windows(s, items + [items[4]])  # one already stored, one repeated in the batch
        s.commit()
        assert got == [True, True, False, True, True, True, False]
        assert s.scalar(select(func.count()).select_from(m.Window)) == 6
        assert s.scalar(select(func.count()).select_from(m.Pole)) == 12
        assert sorted((t.point_id, t.mode, t.n) for t in s.scalars(select(m.ModeTrack))) == [
            (1, 1, 3), (1, 2, 3), (2, 1, 3), (2, 2, 3)]
        run = s.scalars(select(m.Run)).one()
        assert (run.t_start_ns, run.t_end_ns) == (T0, T0 + 6 * DT)


def test_save_windows_of_nothing(Session):
    with Session() as s:
        assert repo.save_windows(s, []) == []


_INIT = """
import sys
from service.store.db import init_db, make_engine
e = make_engine(sys.argv[1])
init_db(e)
e.dispose()
"""


def test_concurrent_init_db_from_processes_is_safe(db_url):
    """Workers and API replicas starting at once all call init_db on an empty database."""
    root = Path(__file__).resolve().parents[2]
    procs = [subprocess.Popen([sys.executable, "-c", _INIT, db_url], cwd=root, stderr=subprocess.PIPE)
             for _ in range(3)]
    errs = [p.communicate(timeout=240)[1].decode() for p in procs]
    assert [p.returncode for p in procs] == [0, 0, 0], errs
    eng = make_engine(db_url)
    assert TABLES <= set(inspect(eng).get_table_names())
    eng.dispose()
