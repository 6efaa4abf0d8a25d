"""The hourly rollup (``pole_hourly``) against brute force over the stored poles, SQLite and PostgreSQL:
maintained on ingest by both ingest paths, idempotent under repeated windows, equal to a rebuild
from the poles, and ``pole_trend`` / ``fleet_aggregates`` / ``machines_zeta_below`` (which read it) equal to
aggregating the poles."""
from __future__ import annotations

import random

import pytest
from sqlalchemy import select

from service.store import aggregates as agg
from service.store import models as m
from service.store import repository as repo
from service.store.ingest import PointIds, save_windows_cached
from service.store.queries import PoleFilter

from .conftest import pole, window

HOUR = repo.HOUR_NS
BASE = 1_800_000_000_000_000_000  # on a UTC hour [ns]
assert BASE % HOUR == 0


def _items(rnd: random.Random, n: int) -> list:
    """Windows of 2 machines x 2 points at random times over ~7 h, random channels, modes, OK flags."""
    out = []
    for seq in range(n):
        mach, pt = rnd.choice(["m1", "m2"]), rnd.choice(["p1", "p2"])
        t0 = BASE + rnd.randrange(0, 7 * HOUR)
        poles = {ch: [pole(k, 40.0 * k + rnd.gauss(0, 1), 0.03 + rnd.random() * 0.04) for k in rnd.sample([1, 2, 3], 2)]
                 for ch in rnd.sample(["x", "y"], rnd.randint(1, 2))}
        out.append(window(seq, machine=mach, point=pt, t0_ns=t0, poles=poles,
                          quality=("clipping",) if rnd.random() < 0.2 else ()))
    return out


def _poles(s) -> list:
    return s.execute(select(m.Pole.machine_id, m.Pole.point_id, m.Pole.channel, m.Pole.mode, m.Pole.ok, m.Pole.t_ns,
                            m.Pole.f_hz, m.Pole.zeta)).all()


def _hourly(s) -> dict:
    H = m.PoleHourly
    return {(r.machine_id, r.hour, r.point_id, r.channel, r.mode, r.ok): (r.n, r.f_sum, r.f_sq, r.f_min, r.f_max,
                                                                         r.zeta_sum, r.zeta_sq, r.zeta_min,
                                                                         r.zeta_max, r.t_max_ns)
            for r in s.execute(select(*H.__table__.c))}


def _brute_hourly(poles) -> dict:
    g: dict = {}
    for mid, pid, ch, mode, ok, t, f, z in poles:
        g.setdefault((mid, t // HOUR, pid, ch, mode, ok), []).append((t, f, z))
    return {k: (len(v), sum(f for _, f, _ in v), sum(f * f for _, f, _ in v), min(f for _, f, _ in v),
                max(f for _, f, _ in v), sum(z for _, _, z in v), sum(z * z for _, _, z in v),
                min(z for _, _, z in v), max(z for _, _, z in v), max(t for t, _, _ in v)) for k, v in g.items()}


def _assert_close(got: dict, expect: dict) -> None:
    assert got.keys() == expect.keys() and got
    for k in got:
        assert got[k] == pytest.approx(expect[k], rel=1e-12), k


@pytest.fixture
def filled(Session):
    """Half the windows through save_windows (batches, with repeats), half through the worker's
    save_windows_cached, then everything again: the repeats must change nothing."""
    items = _items(random.Random(7), 160)
    ids = PointIds()
    with Session() as s:
        for i in range(0, 80, 16):
            repo.save_windows(s, items[i : i + 16] + items[i : i + 3])
        s.commit()
        for i in range(80, 160, 20):
            save_windows_cached(s, items[i : i + 20], ids)
        s.commit()
        ids.commit()
        assert not any(repo.save_windows(s, items[:90]))
        assert not any(new for new, _, _ in save_windows_cached(s, items[70:], ids))
        repo.save_window(s, *items[5])
        s.commit()
    return Session


def test_rollup_equals_brute_force_and_a_rebuild(filled) -> None:
    with filled() as s:
        poles = _poles(s)
        assert len(poles) > 300
        _assert_close(_hourly(s), _brute_hourly(poles))
        before = _hourly(s)
        assert repo.rebuild_hourly(s, t_from=BASE + 2 * HOUR + 5, t_to=BASE + 4 * HOUR + 1) > 0
        _assert_close(_hourly(s), before)
        repo.rebuild_hourly(s)
        _assert_close(_hourly(s), before)


def _brute_trend(poles, mid, t_from, t_to, width, mode, ok_only) -> dict:
    g: dict = {}
    for m_, pid, ch, md, ok, t, f, z in poles:
        if m_ == mid and t_from <= t < t_to and (mode is None or md == mode) and (ok or not ok_only):
            g.setdefault((pid, ch, md, t_from + (t - t_from) // width * width), []).append((f, z))
    return {k: (len(v), sum(f for f, _ in v) / len(v), min(f for f, _ in v), max(f for f, _ in v),
                sum(z for _, z in v) / len(v), min(z for _, z in v)) for k, v in g.items()}


@pytest.mark.parametrize("t_from,t_to,bucket_s", [
    (BASE, BASE + 7 * HOUR, 3600),                 # whole hours: rollup only
    (BASE + HOUR, BASE + 5 * HOUR + 1234567, 3600),  # partial last hour from the poles
    (BASE, BASE + 8 * HOUR, 7200),                  # two-hour buckets from the rollup
    (BASE + 1800 * 10**9, BASE + 6 * HOUR, 3600),   # not on an hour: every pole
    (BASE, BASE + 7 * HOUR, 900),                   # sub-hour buckets: every pole
])
@pytest.mark.parametrize("mode,ok_only", [(None, True), (2, False)])
def test_trend_equals_brute_force(filled, t_from, t_to, bucket_s, mode, ok_only) -> None:
    with filled() as s:
        poles = _poles(s)
        for mid in {p[0] for p in poles}:
            got = {(r.point_id, r.channel, r.mode, r.t_ns): (r.n, r.f_hz_mean, r.f_hz_min, r.f_hz_max, r.zeta_mean,
                                                              r.zeta_min)
                   for r in repo.pole_trend(s, mid, t_from=t_from, t_to=t_to, bucket_s=bucket_s, mode=mode,
                                            ok_only=ok_only)}
            _assert_close(got, _brute_trend(poles, mid, t_from, t_to, bucket_s * 10**9, mode, ok_only))


_FLEET_FILTERS = {
    "none": {},
    "channel x, point p1": {"channels": ["x"], "points": ["p1"]},
    "site, modes 1 and 3": {"site": "s1", "modes": [1, 3]},
    "zeta range (raw poles only)": {"zeta_min": 0.035, "zeta_max": 0.06},
}


@pytest.mark.parametrize("t_from,t_to", [
    (BASE + HOUR, BASE + 4 * HOUR),                       # whole hours
    (BASE + HOUR + 17, BASE + 5 * HOUR - 3),              # partial hours at both ends
    (BASE + 2 * HOUR + 5, None),                          # open end
    (BASE + 2 * HOUR + 5, BASE + 2 * HOUR + 1800 * 10**9),  # inside one hour
    (BASE - 3 * HOUR, None),                              # everything
])
@pytest.mark.parametrize("mode,ok_only", [(None, True), (1, False)])
@pytest.mark.parametrize("extra", list(_FLEET_FILTERS), ids=list(_FLEET_FILTERS))
def test_fleet_aggregates_equal_brute_force(filled, t_from, t_to, mode, ok_only, extra) -> None:
    """The rollup path (whole hours from pole_hourly) and the raw path (every pole) of
    fleet_aggregates both equal aggregating the stored poles in Python."""
    kw = dict(_FLEET_FILTERS[extra])
    if mode is not None:
        kw.setdefault("modes", [mode])
    f = PoleFilter(t_from=t_from, t_to=t_to, ok_only=ok_only, **kw)
    with filled() as s:
        names = {i: n for i, n in s.execute(select(m.Point.id, m.Point.name))}
        g: dict = {}
        for mid, pid, ch, md, ok, t, fr, z in _poles(s):
            if (t >= t_from and (t_to is None or t < t_to) and (not f.modes or md in f.modes) and (ok or not ok_only)
                    and (not f.channels or ch in f.channels) and (not f.points or names[pid] in f.points)
                    and (f.zeta_min is None or f.zeta_min <= z <= f.zeta_max)):
                g.setdefault((mid, md), []).append((t, fr, z))
        expect = {k: (len(v), sum(fr for _, fr, _ in v) / len(v), min(fr for _, fr, _ in v), max(fr for _, fr, _ in v),
                      sum(z for _, _, z in v) / len(v), min(z for _, _, z in v), max(z for _, _, z in v),
                      min(t for t, _, _ in v), max(t for t, _, _ in v)) for k, v in g.items()}
        for use_rollup in (True, False):
            rows = agg.fleet_aggregates(s, f, use_rollup=use_rollup)
            got = {(r.machine_id, r.mode): (r.n, r.f_hz_mean, r.f_hz_min, r.f_hz_max, r.zeta_mean, r.zeta_min,
                                            r.zeta_max, r.first_t_ns, r.last_t_ns) for r in rows}
            _assert_close(got, expect)
            assert [(r.site, r.machine, r.mode) for r in rows] == sorted((r.site, r.machine, r.mode) for r in rows)


def test_fleet_aggregates_refuse_unbounded_and_upside_down(filled) -> None:
    with filled() as s:
        with pytest.raises(ValueError, match="bounded in time"):
            agg.fleet_aggregates(s, PoleFilter())
        with pytest.raises(ValueError, match="zeta: lower bound"):
            agg.fleet_aggregates(s, PoleFilter(t_from=BASE, zeta_min=0.5, zeta_max=0.1))
        assert agg.fleet_aggregates(s, PoleFilter(t_from=BASE + HOUR, t_to=BASE + HOUR)) == []


@pytest.mark.parametrize("t_from,t_to", [
    (BASE + HOUR + 17, BASE + 5 * HOUR - 3), (BASE + 2 * HOUR + 5, None), (BASE - HOUR, BASE + 3 * HOUR),
])
@pytest.mark.parametrize("zeta_max,mode,ok_only", [(0.045, 1, True), (0.06, 2, False), (0.031, 3, True)])
def test_zeta_below_equals_brute_force(filled, t_from, t_to, zeta_max, mode, ok_only) -> None:
    with filled() as s:
        g: dict = {}
        for mid, _, _, md, ok, t, _, z in _poles(s):
            if (t >= t_from and (t_to is None or t < t_to) and md == mode and z < zeta_max and (ok or not ok_only)):
                g.setdefault(mid, []).append((t, z))
        expect = {k: (min(z for _, z in v), len(v), min(t for t, _ in v), max(t for t, _ in v)) for k, v in g.items()}
        got = {r.machine_id: (r.min_zeta, r.n, r.first_t_ns, r.last_t_ns)
               for r in repo.machines_zeta_below(s, zeta_max=zeta_max, mode=mode, t_from=t_from, t_to=t_to,
                                                 ok_only=ok_only)}
        assert expect, "the case must select something"
        assert got == expect
