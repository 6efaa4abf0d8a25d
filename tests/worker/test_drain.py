"""The adaptive drain: a burst is split (slow start after idle, doubling while a backlog lasts, a
time budget per batch), and splitting changes nothing in what is stored or published."""
from __future__ import annotations

import threading

import pytest
from sqlalchemy import func, select

from schemas.alarms import AlarmRuleIn, RuleKind, RuleSpec
from service.alarms import create_rule
from service.store import models as m
from service.worker import BatchedSink, DrainPolicy, Worker
from tests.worker.test_fast_path import IDENT, Bus, ar2, dump, frame


def test_slow_start_after_idle_then_doubling_up_to_the_batch_size():
    d = DrainPolicy(batch_size=64, min_batch=4, batch_time_s=10.0)
    sizes = []
    for _ in range(6):
        n = d.size()
        sizes.append(n)
        d.taken(n, backlog=True)
        d.measured(n, 0.001 * n)
    assert sizes == [4, 8, 16, 32, 64, 64]
    d.taken(3, backlog=False)  # the queue ran empty: the next burst starts small again
    assert d.size() == 4


def test_time_budget_caps_the_batch_by_the_measured_cost_per_window():
    d = DrainPolicy(batch_size=64, min_batch=2, batch_time_s=0.05)
    for _ in range(10):
        n = d.size()
        d.taken(n, backlog=True)
        d.measured(n, 0.01 * n)  # 10 ms per window: 5 fit the budget
    assert d.size() == 5
    slow = DrainPolicy(batch_size=64, min_batch=2, batch_time_s=0.05)
    slow.taken(2, backlog=True)
    slow.measured(2, 2.0)  # slower than the budget allows: never below min_batch
    assert slow.size() == 2


@pytest.mark.parametrize("kw", [dict(batch_size=0), dict(min_batch=0), dict(batch_time_s=0.0)])
def test_bad_settings_are_refused(kw):
    with pytest.raises(ValueError):
        DrainPolicy(**kw)


@pytest.mark.parametrize("stages", [1, 2])
def test_a_queued_burst_is_processed_in_growing_batches_and_stores_what_one_batch_stores(db_pair, stages):
    split_db, whole_db = db_pair
    for sf in db_pair:
        with sf() as s:
            create_rule(s, AlarmRuleIn(name="floor", spec=RuleSpec(kind=RuleKind.damping_floor, alert=0.02)))
            s.commit()
    normal, fault = ar2(0.05, 1), ar2(0.004, 2)
    burst = [frame(f"m{i}", seq, fault if seq == 1 else normal) for seq in range(3) for i in range(10)]

    worker = Worker(Bus(), BatchedSink(split_db), ident=IDENT, batch_size=16, min_batch=2, batch_time_s=60.0, stages=stages)
    sizes: list[int] = []     # identification batches
    stored: list[int] = []    # store rounds (transactions)
    prepare, finish = worker.pipeline.prepare, worker.pipeline.finish

    def record(frames):
        sizes.append(len(frames))
        return prepare(frames)

    def record_store(prepared):
        stored.append(len(prepared.slots))
        return finish(prepared)

    worker.pipeline.prepare, worker.pipeline.finish = record, record_store
    for f in burst:  # the whole burst is waiting before the thread takes the first frame
        worker.queue.put(f)
    worker.queue.put(None)
    t = threading.Thread(target=worker.run)
    t.start()
    t.join(120)
    assert not t.is_alive() and worker.wait_idle(0)
    assert sizes == [2, 4, 8, 16]  # 30 frames: 2 + 4 + 8 + the remaining 16
    assert sum(stored) == 30 and max(stored) <= 16  # prepared batches merged per store round, within batch_size
    if stages == 1:
        assert stored == sizes

    whole = Worker(Bus(), BatchedSink(whole_db), ident=IDENT)
    assert whole.process_batch(burst) == [True] * len(burst)
    assert worker.stats.batches == len(stored)
    assert dict(worker.stats.as_dict(), batches=0) == whole.stats.as_dict() and worker.stats.alarms > 0
    assert dump(split_db) == dump(whole_db)
    with split_db() as s:
        assert s.scalar(select(func.count()).select_from(m.Window)) == len(burst)


def test_linger_waits_for_a_batch_to_fill_and_stops_at_the_stop_sentinel(db):
    """Frames trickling in within the linger time form one batch; without linger each its own."""
    data = ar2(0.05, 3)
    for linger, expected in ((30.0, [3]), (0.0, [1, 1, 1])):
        worker = Worker(Bus(), BatchedSink(db), ident=IDENT, min_batch=3, linger_s=linger)
        sizes: list[int] = []
        prepare = worker.pipeline.prepare
        worker.pipeline.prepare = lambda frames, p=prepare, s=sizes: (s.append(len(frames)), p(frames))[1]
        t = threading.Thread(target=worker.run)
        t.start()
        for seq in range(3):
            worker.queue.put(frame(f"lin{linger:g}", seq, data))
            if not linger:
                assert worker.wait_idle(60)  # the previous frame is through before the next comes
        assert worker.wait_idle(120)
        worker.queue.put(None)
        t.join(60)
        assert not t.is_alive() and sizes == expected and worker.stats.stored == 3
