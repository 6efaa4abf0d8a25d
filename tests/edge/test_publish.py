"""Agent over real Zenoh sessions on loopback, against a stand-in acking subscriber."""
import logging
import threading

import numpy as np
import zenoh

from edge.agent import Agent, AgentConfig
from edge.buffer import Buffer
from edge.sources.base import ArraySource
from schemas import keys
from schemas.wire import GapFrame, Quality, TransientState
from tests.edge.conftest import Acker, startup_arrays, wait_acker_linked, wait_matched, wait_until


def agent_for(session, data, buffer=None, **kw):
    cfg = AgentConfig(site="s1", machine="m1", point="p1", rate=0, ack_timeout=0.5, probe_every=0.2, drain_timeout=15, **kw)
    return Agent(ArraySource(1024.0, data["x"], data["y"], data["key"], chunk=512), session, cfg, buffer or Buffer())


def test_every_window_arrives_once_with_its_channels(zenoh_pair):
    a, b = zenoh_pair
    acker = Acker(b)
    data = startup_arrays()
    agent = agent_for(a, data)
    try:
        wait_acker_linked(a, b)
        res = agent.run()
    finally:
        agent.close()
        acker.close()
    assert res.unacked == 0 and res.published == res.kept == len(data["x"]) // 512
    assert sorted(s for _, s in acker.stored) == list(range(res.published))
    h, samples = acker.stored[("p1", 30)]
    assert h.channels == ["x", "y", "angle"] and h.units == ["m", "m", "rad"]
    assert h.state == TransientState.startup and h.ok and h.speed_rpm > 1000
    np.testing.assert_allclose(samples[0], data["x"][30 * 512 : 31 * 512], rtol=1e-6)  # float32 on the wire


def test_outage_is_bridged_by_store_and_forward(zenoh_pair):
    a, b = zenoh_pair
    acker = Acker(b)
    data = startup_arrays()
    agent = agent_for(a, data)
    agent.config.rate = 10.0  # 2 s of wall time
    orig = agent.publisher.publish_many
    def publish_many(point, windows):  # outage from window 10 to 25: the worker is away
        seqs = []
        for w in windows:
            n = agent.publisher.stats.published  # = the seq this window gets (fresh buffer)
            acker.enabled = not (10 <= n < 25)
            seqs += orig(point, [w])
        return seqs
    agent.publisher.publish_many = publish_many
    try:
        wait_acker_linked(a, b)
        res = agent.run()
    finally:
        agent.close()
        acker.close()
    assert res.unacked == 0 and res.evicted == 0
    assert sorted(s for _, s in acker.stored) == list(range(res.published))
    replayed = [s for (_, s), (h, _) in acker.stored.items() if Quality.replayed in h.quality]
    assert set(range(10, 25)) <= set(replayed)
    assert all(h.ok for h, _ in acker.stored.values() if h.seq > 3)  # replayed is informational


def test_full_buffer_keeps_the_newest_and_reports_the_gap(zenoh_pair, caplog):
    a, b = zenoh_pair
    gaps = []
    sub = b.declare_subscriber(keys.ALL_GAPS, lambda s: gaps.append(GapFrame.model_validate_json(s.payload.to_bytes())))
    data = startup_arrays(10.0)
    agent = agent_for(a, data, buffer=Buffer(max_frames=5))
    agent.config.drain_timeout = 0.2
    try:
        wait_matched(a, keys.gap_key("s1", "m1", "p1"))
        with caplog.at_level(logging.WARNING):
            res = agent.run()
        assert wait_until(lambda: len(gaps) == res.published - 5, 60.0)
    finally:
        sub.undeclare()
        agent.close()
    assert agent.buffer.seqs("p1") == list(range(res.published - 5, res.published))
    assert res.evicted == res.published - 5
    assert [g.first_seq for g in gaps] == list(range(res.published - 5))
    assert any("FULL" in r.message for r in caplog.records) and any("GAP" in r.message for r in caplog.records)


def test_presence_token_follows_the_agent(zenoh_pair):
    a, b = zenoh_pair
    alive = set()
    def on(sample):
        k = keys.parse_alive_key(str(sample.key_expr))
        (alive.add if sample.kind == zenoh.SampleKind.PUT else alive.discard)(k)
    sub = b.liveliness().declare_subscriber(keys.ALL_ALIVE, on)
    data = startup_arrays(8.0)
    agent = agent_for(a, data)
    agent.config.rate = 4.0
    agent.config.drain_timeout = 0.0
    t = threading.Thread(target=agent.run)
    try:
        t.start()
        # conditions, not latencies: the token appears while the agent runs and goes when it ends
        assert wait_until(lambda: ("s1", "m1") in alive, 60.0)
        t.join(60)
        assert not t.is_alive()
        assert wait_until(lambda: ("s1", "m1") not in alive, 60.0)
    finally:
        t.join(10)
        sub.undeclare()
        agent.close()


def test_damaged_recording_arrives_flagged(zenoh_pair, tmp_path):
    """NaN, flatline, clipping and a lost keyphasor in one replayed file: each shows as a flag."""
    from edge.sources.replay import ReplaySource, write_table

    a, b = zenoh_pair
    acker = Acker(b)
    fs = 1024.0
    data = startup_arrays(16.0, fs=fs, rpm1=3000.0, rest=0.0)
    x, y, key = data["x"].copy(), data["y"].copy(), data["key"].copy()

    def sec(s0, s1):
        return slice(int(s0 * fs), int(s1 * fs))

    x[sec(5, 6)][::50] = np.nan
    y[sec(7, 8)] = 1e-3
    x[sec(9, 10)] = np.clip(x[sec(9, 10)], None, 1e-3 + 10e-6)
    key[sec(11, 13)] = 0.0
    path = write_table(tmp_path / "damaged.parquet", {"x": x, "y": y, "key": key}, fs)
    cfg = AgentConfig(site="s1", machine="m1", point="p1", rate=0, ack_timeout=0.5, drain_timeout=15, keyphasor={"min_rpm": 300})
    agent = Agent(ReplaySource(path), a, cfg, Buffer())
    try:
        wait_acker_linked(a, b)
        res = agent.run()
    finally:
        agent.close()
        acker.close()
    assert res.unacked == 0
    flags = {h.t0_ns: set(h.quality) for h, _ in acker.stored.values()}
    t0 = min(flags)

    def at(s):
        return flags[t0 + int(round(int(s * fs) // 512 * 512 / fs * 1e9))]

    assert at(3.0) == set()
    assert Quality.nan in at(5.5)
    assert Quality.flatline in at(7.5)
    assert Quality.clipping in at(9.5)
    assert Quality.no_keyphasor in at(12.5)
    assert at(15.0) == set()


def test_restarted_agent_replays_the_old_buffer_and_continues_numbering(zenoh_pair, tmp_path):
    a, b = zenoh_pair
    path = tmp_path / "buffer.sqlite"
    first = agent_for(a, startup_arrays(6.0), buffer=Buffer(path))
    first.config.drain_timeout = 0.0
    try:
        r1 = first.run()  # nobody listens: everything stays in the buffer
    finally:
        first.close()
        first.buffer.close()
    assert r1.unacked == r1.published > 0
    acker = Acker(b)
    second = agent_for(a, startup_arrays(4.0, seed=1), buffer=Buffer(path))
    try:
        wait_acker_linked(a, b)
        r2 = second.run()
    finally:
        second.close()
        acker.close()
    assert r2.first_seq == r1.published  # numbering continues after the old windows
    assert r2.unacked == 0
    assert sorted(s for _, s in acker.stored) == list(range(r1.published + r2.published))
    assert all(Quality.replayed in acker.stored[("p1", s)][0].quality for s in range(r1.published))
