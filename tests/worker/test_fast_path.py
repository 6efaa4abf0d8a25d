"""The worker's batched path (cached ids and rules, bulk ingest, batched alarms) against the
per-window reference path (save_window + evaluate window by window), on SQLite and PostgreSQL."""
from __future__ import annotations

import json
from datetime import UTC, datetime, timedelta

import numpy as np
from sqlalchemy import delete, select, update

from schemas.alarms import AlarmRuleIn, RuleKind, RuleSpec
from schemas.wire import TransientState, WindowHeader, encode_window
from service.alarms import create_rule
from service.alarms.cache import RuleCache
from service.ident import IdentConfig
from service.store import models as m
from service.store.ingest import PointIds, save_windows_cached
from service.store.repository import save_window
from service.worker import BatchedSink, Worker, worker_path
from tests.helpers.store import pole, window

FS, N = 512.0, 512
IDENT = IdentConfig(order=2, harmonics=2, forgetting=0.99)


class Bus:
    """Collects what the worker publishes, by key suffix."""

    def __init__(self) -> None:
        self.sent: list[tuple[str, dict]] = []

    def declare_publisher(self, key, **_):
        bus = self

        class _P:
            def put(self, payload) -> None:
                bus.sent.append((key, json.loads(payload)))

        return _P()

    def of(self, suffix: str) -> list[tuple[str, dict]]:
        return [(k, v) for k, v in self.sent if k.endswith(suffix)]


def ar2(zeta: float, seed: int, f: float = 44.0) -> np.ndarray:
    """(x, y, angle) of an AR(2) process whose pole has damping ratio ``zeta`` at ``f`` Hz."""
    rng = np.random.default_rng(seed)
    r, th = np.exp(-zeta * 2 * np.pi * f / FS), 2 * np.pi * f * np.sqrt(1 - zeta**2) / FS
    e = rng.standard_normal((2, N + 200)) * 1e-6
    y = np.zeros_like(e)
    for t in range(2, N + 200):
        y[:, t] = 2 * r * np.cos(th) * y[:, t - 1] - r * r * y[:, t - 2] + e[:, t]
    return np.vstack([y[:, 200:], np.mod(np.arange(N) * 2 * np.pi * 25.0 / FS, 2 * np.pi)])


def frame(machine: str, seq: int, data: np.ndarray, site: str = "s1", run_id: str | None = None) -> bytes:
    h = WindowHeader(site=site, machine=machine, point="p1", seq=seq, t0_ns=1_800_000_000_000_000_000 + seq * 10**9,
                     fs=FS, n=N, channels=["x", "y", "angle"], units=["m", "m", "rad"], speed_rpm=1500.0,
                     state=TransientState.steady, run_id=run_id)
    return encode_window(h, data)


def traffic() -> list[list[bytes]]:
    """Batches as a worker drains them: 6 machines on 2 sites, every 3rd window lightly damped
    (activates a damping floor, the next clears it), a resend inside a batch, a late (out of
    sequence) window, a malformed frame, windows of a run."""
    normal = [ar2(0.05, s) for s in range(4)]
    fault = [ar2(0.004, 10 + s) for s in range(2)]
    frames = []
    for seq in range(9):
        for i in range(6):
            data = fault[seq % 2] if seq % 3 == 2 else normal[(seq + i) % 4]
            frames.append(frame(f"m{i}", seq, data, site=f"s{i % 2}", run_id="r1" if i == 0 else None))
    late = frames.pop(6 * 3 + 1)      # m1 seq 3 arrives later, after seq 4
    frames.insert(6 * 5, late)
    frames.insert(10, frames[4])      # a resend inside the batch
    frames.insert(20, b"PWW1 garbage")
    return [frames[i:i + 16] for i in range(0, len(frames), 16)]


def dump(sf) -> dict:
    """Everything the worker writes, by natural keys (no surrogate ids, no wall-clock times)."""
    with sf() as s:
        pt = {p.id: (site, mach, p.name) for p, mach, site in s.execute(
            select(m.Point, m.Machine.name, m.Site.name).join(m.Machine, m.Machine.id == m.Point.machine_id)
            .join(m.Site, m.Site.id == m.Machine.site_id))}
        runs = {r.id: r.run_key for r in s.scalars(select(m.Run))}
        wid = {}
        windows = []
        for w in s.scalars(select(m.Window)):
            wid[w.id] = (pt[w.point_id], w.seq)
            windows.append((pt[w.point_id], w.seq, w.t0_ns, w.t1_ns, w.speed_rpm, w.state, tuple(w.quality), w.ok,
                            runs.get(w.run_id)))
        # in id order: pole ids follow the windows as one-by-one saves hand them out
        poles = [(wid[p.window_id], p.channel, p.mode, p.ok, p.harmonic, round(p.f_hz, 9), round(p.zeta, 9),
                  round(p.cov_fz_ff, 15)) for p in s.scalars(select(m.Pole).order_by(m.Pole.id))]
        hourly = sorted((pt[h.point_id], h.hour, h.channel, h.mode, h.ok, h.n, round(h.f_sum, 6), round(h.f_sq, 4),
                         h.f_min, h.f_max, round(h.zeta_sum, 9), h.zeta_min, h.zeta_max, h.t_max_ns)
                        for h in s.scalars(select(m.PoleHourly)))
        tracks = [(pt[t.point_id], t.channel, t.mode, t.n, t.first_t_ns, t.last_t_ns, round(t.f_sum, 6))
                  for t in s.scalars(select(m.ModeTrack))]
        run_rows = [(r.run_key, r.state, r.t_start_ns, r.t_end_ns, r.rpm_min, r.rpm_max) for r in s.scalars(select(m.Run))]
        alarms = {a.id: (a.rule_id, pt[a.point_id], a.channel) for a in s.scalars(select(m.Alarm))}
        alarm_rows = [(alarms[a.id], a.state, a.level, json.dumps(a.condition, sort_keys=True), a.value,
                       a.class_name, a.acked_by, a.acked_at is not None, a.shelved_until, a.active_since is not None)
                      for a in s.scalars(select(m.Alarm))]
        events = [(alarms[e.alarm_id], e.event, e.from_state, e.to_state, e.level, e.value, e.message, e.user)
                  for e in s.scalars(select(m.AlarmEvent).order_by(m.AlarmEvent.id))]
    return dict(windows=sorted(windows), poles=poles, hourly=hourly, tracks=sorted(tracks), runs=sorted(run_rows),
                alarms=sorted(alarm_rows, key=repr), events=events)


def _events(bus: Bus) -> list[tuple]:
    return [(k, v["machine"], v["point"], v["channel"], v["event"], v["to_state"], v["level"], v["message"])
            for k, v in bus.of("/alarms")]


def test_batched_path_stores_and_publishes_what_the_reference_path_does(db_pair):
    ref_db, fast_db = db_pair
    for sf in db_pair:
        with sf() as s:
            create_rule(s, AlarmRuleIn(name="floor", spec=RuleSpec(kind=RuleKind.damping_floor, alert=0.02)))
            s.commit()
    ref_bus, fast_bus = Bus(), Bus()
    ref = Worker(ref_bus, ident=IDENT, **worker_path("legacy", ref_db))
    fast = Worker(fast_bus, BatchedSink(fast_db), ident=IDENT)
    for batch in traffic():
        assert fast.process_batch(batch) == ref.process_batch(batch)
    assert fast.stats.as_dict() == ref.stats.as_dict()
    assert ref.stats.malformed == 1 and ref.stats.duplicates == 1 and ref.stats.alarms > 0
    a, b = dump(ref_db), dump(fast_db)
    assert len(a["windows"]) == 6 * 9 and a["events"] and a["runs"]
    assert b == a
    assert _events(fast_bus) == _events(ref_bus)
    assert sorted(str(v) for _, v in fast_bus.of("/ack")) == sorted(str(v) for _, v in ref_bus.of("/ack"))
    assert [v for _, v in fast_bus.of("/poles")] == [v for _, v in ref_bus.of("/poles")]


def test_operator_actions_between_batches_come_out_as_on_the_reference_path(db_pair):
    """Acknowledged, shelved (timed, so data arrival expires it) and removed-from-service alarm rows
    go through the batched path's one-statement lock / update / event insert as through evaluate."""
    from service.alarms import acknowledge, set_in_service, shelve

    for sf in db_pair:
        with sf() as s:
            create_rule(s, AlarmRuleIn(name="floor", spec=RuleSpec(kind=RuleKind.damping_floor, alert=0.02)))
            s.commit()
    normal, fault = ar2(0.05, 1), ar2(0.004, 2)
    ref = Worker(Bus(), ident=IDENT, **worker_path("legacy", db_pair[0]))
    fast = Worker(Bus(), BatchedSink(db_pair[1]), ident=IDENT)
    t0 = datetime.now(UTC) - timedelta(minutes=2)  # operator time; the workers use the wall clock

    def both(batch) -> None:
        assert fast.process_batch(batch) == ref.process_batch(batch)

    def act(fn, machine: str, **kw) -> None:
        for sf in db_pair:
            with sf() as s:
                aid = s.scalar(select(m.Alarm.id).join(m.Machine, m.Machine.id == m.Alarm.machine_id)
                               .where(m.Machine.name == machine, m.Alarm.channel == "x"))
                fn(s, aid, **kw)
                s.commit()

    both([frame(f"m{i}", 0, fault) for i in range(3)])            # all three activate
    act(acknowledge, "m0", user="op", now=t0)
    act(shelve, "m1", user="op", now=t0, until=t0 + timedelta(days=3650))  # still shelved at the next windows
    act(shelve, "m2", user="op", now=t0, until=t0 + timedelta(minutes=1))  # expired when the next window comes
    both([frame(f"m{i}", 1, normal) for i in range(3)] + [frame(f"m{i}", 2, fault) for i in range(3)])
    act(set_in_service, "m0", in_service=False, user="op", now=t0)
    both([frame(f"m{i}", 3, normal) for i in range(3)])
    a, b = dump(db_pair[0]), dump(db_pair[1])
    assert {r[1] for r in a["alarms"]} >= {"shelved", "out_of_service"} and any(r[8] for r in a["alarms"])
    assert {e[1] for e in a["events"] if e[7] == "op"} >= {"ack", "shelve", "remove"}
    assert "shelve_expired" in {e[1] for e in a["events"]}
    assert b == a


def test_bulk_ingest_writes_exactly_what_save_window_writes(db_pair):
    ref_db, fast_db = db_pair
    items = [
        window(0), window(1, quality=["clipping"]), window(4, quality=["replayed"]), window(0),  # a resend inside the call
        window(2, machine="m2", run_id="run-7", state=TransientState.startup, speed_rpm=600.0),
        window(3, machine="m2", run_id="run-7", state=TransientState.steady, speed_rpm=900.0),
        window(1, site="s2", point="p9", poles={"x": [pole(1, 40.0, 0.04)], "y": [pole(1, 41.0, 0.05)]}),
    ]
    with ref_db() as s:
        expected = [save_window(s, h, f) for h, f in items]
        s.commit()
    with ref_db() as s:  # a second delivery of everything: all duplicates
        assert [save_window(s, h, f) for h, f in items] == [False] * len(items)
        s.commit()
    ids = PointIds()
    with fast_db() as s:
        got = save_windows_cached(s, items, ids)
        s.commit()
    ids.commit()
    assert [g[0] for g in got] == expected == [True, True, True, False, True, True, True]
    with fast_db() as s:
        again = save_windows_cached(s, items, ids)
        s.commit()
        assert [g[0] for g in again] == [False] * len(items)
        pid = s.scalar(select(m.Point.id).join(m.Machine).where(m.Machine.name == "m2"))
        assert {g[2] for g, (h, _) in zip(again, items) if h.machine == "m2"} == {pid}
    assert dump(fast_db) == dump(ref_db)


def test_rule_cache_sees_a_rule_created_changed_and_disabled_after_the_worker_started(db):
    bus = Bus()
    worker = Worker(bus, BatchedSink(db), ident=IDENT)
    fault, normal = ar2(0.004, 1), ar2(0.05, 2)
    seq = iter(range(100))

    def send(data) -> int:
        before = len(bus.of("/alarms"))
        assert worker.process_batch([frame("m1", next(seq), data)]) == [True]
        return len(bus.of("/alarms")) - before

    assert send(fault) == 0  # no rules yet
    with db() as s:
        rule = create_rule(s, AlarmRuleIn(name="floor", spec=RuleSpec(kind=RuleKind.damping_floor, alert=0.02)))
        s.commit()
    assert send(fault) > 0, "the rule created after start is evaluated"
    reloads = worker.sink.rules.reloads
    send(normal)
    assert worker.sink.rules.reloads == reloads, "an unchanged rule table is not parsed again"
    with db() as s:  # the API edits the rule: a floor below any damping seen cannot activate
        s.execute(update(m.AlarmRule).where(m.AlarmRule.id == rule.id).values(
            spec=RuleSpec(kind=RuleKind.damping_floor, alert=1e-9).model_dump(mode="json")))
        s.commit()
    assert send(fault) == 0
    with db() as s:
        s.execute(update(m.AlarmRule).where(m.AlarmRule.id == rule.id).values(
            enabled=False, spec=RuleSpec(kind=RuleKind.damping_floor, alert=0.02).model_dump(mode="json")))
        s.commit()
    with db() as s:
        before = s.execute(select(m.Alarm.state, m.Alarm.updated_at)).all()
    assert send(normal) == 0 and send(fault) == 0, "a disabled rule is not evaluated"
    with db() as s:
        assert s.execute(select(m.Alarm.state, m.Alarm.updated_at)).all() == before


def test_rule_cache_refresh_is_one_listing_and_filters_per_machine(db):
    with db() as s:
        s.add_all([m.Site(id=1, name="s"), m.Machine(id=1, site_id=1, name="a"), m.Machine(id=2, site_id=1, name="b")])
        s.flush()
        for name, mid in (("fleet", None), ("only-a", 1)):
            create_rule(s, AlarmRuleIn(name=name, machine_id=mid, spec=RuleSpec(kind=RuleKind.damping_floor, alert=0.02)))
        s.add(m.AlarmRule(name="broken", kind="damping_floor", spec={"kind": "no such kind"}))
        s.commit()
        cache = RuleCache()
        cache.refresh(s)
        assert [r.name for r in cache.rules_for(1)] == ["fleet", "only-a", "broken"]
        assert [r.name for r in cache.rules_for(2)] == ["fleet", "broken"]
        assert cache.rules_for(2)[1].spec is None and cache.rules_for(2)[1].error
        s.execute(delete(m.AlarmRule).where(m.AlarmRule.name == "only-a"))
        cache.refresh(s)
        assert [r.name for r in cache.rules_for(1)] == ["fleet", "broken"] and cache.reloads == 2


def test_stale_cached_ids_fail_the_batch_and_the_per_frame_retry_stores_every_window(db):
    bus = Bus()
    worker = Worker(bus, BatchedSink(db), ident=IDENT)
    data = ar2(0.05, 3)
    assert worker.process_batch([frame("m1", 0, data), frame("m2", 0, data)]) == [True, True]
    assert len(worker.sink.ids) == 2
    with db() as s:  # the machine is deleted under the running worker (cascades to its point)
        s.execute(delete(m.Machine).where(m.Machine.name == "m1"))
        s.commit()
    assert worker.process_batch([frame("m1", 1, data), frame("m2", 1, data)]) == [True, True]
    assert worker.stats.failed == 0
    with db() as s:
        got = s.execute(select(m.Machine.name, m.Window.seq).join(m.Point, m.Point.machine_id == m.Machine.id)
                        .join(m.Window, m.Window.point_id == m.Point.id)).all()
    assert sorted(got) == [("m1", 1), ("m2", 0), ("m2", 1)]


def test_ids_created_by_a_rolled_back_transaction_are_not_kept(db):
    ids = PointIds()
    with db() as s:
        first = ids.get(s, ("s", "m", "p"))
        s.rollback()
    ids.discard()
    assert len(ids) == 0
    with db() as s:
        again = ids.get(s, ("s", "m", "p"))
        s.commit()
    ids.commit()
    with db() as s:
        assert s.scalar(select(m.Point.id)) == again[2]
    assert len(ids) == 1 and isinstance(first[2], int)


def test_evaluate_batch_needs_an_aware_time(db):
    import pytest

    from service.alarms.cache import evaluate_batch

    with db() as s, pytest.raises(ValueError, match="aware"):
        evaluate_batch(s, [], now=datetime(2027, 1, 1), rules=RuleCache())
    with db() as s:
        assert evaluate_batch(s, [], now=datetime(2027, 1, 1, tzinfo=UTC), rules=RuleCache()) == []
