"""Bus admission (issue #18): spoofed frames, invented machines, unsafe names, poison frames and
oversized frames, replayed against a real worker on a loopback Zenoh bus."""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from edge.agent import AgentConfig
from schemas import keys
from schemas.wire import Quality, decode_window
from service.ingest.admission import check_window
from service.ingest.known import register_machine
from service.store import models

from .busrig import FS, N, Rig, drain, fields, frame, raw_frame, samples, wait_until


def _cli(args: list[str]):
    """The polewatch command line, in process (a subprocess start costs seconds under load)."""
    from typer.testing import CliRunner

    from polewatch.cli import app

    return CliRunner().invoke(app, args, env={"COLUMNS": "300"}, terminal_width=300)


@pytest.fixture
def rig(tmp_path, request):
    kw = getattr(request, "param", {})
    r = Rig(tmp_path, **kw)
    yield r
    r.close()


def test_spoofed_frames_are_refused_counted_and_the_real_machine_loses_nothing(rig):
    w = rig.start_worker()
    attacker = rig.session()
    victim = rig.edge("s", "victim")
    rig.edge("s", "intruder")  # its own machine exists on the bus too
    # header names the victim, key the attacker's machine; and the victim's key with another header
    own_key = rig.raw_publisher(attacker, keys.window_key("s", "intruder", "p1"), matched=True)
    victim_key = rig.raw_publisher(attacker, keys.window_key("s", "victim", "p1"), matched=True)
    for seq in range(20):
        own_key.put(frame("s", "victim", "p1", seq))
        victim_key.put(frame("s", "intruder", "p1", seq))
        victim_key.put(frame("s", "victim", "p2", seq))  # another point of the victim
    assert wait_until(lambda: w.admission.stats.spoofed == 60), w.admission.stats
    assert rig.windows_of("victim") == 0 and rig.windows_of("intruder") == 0
    # the real victim's windows with the same seqs are all stored and acknowledged
    for seq in range(20):
        victim.publish("p1", fields(seq), samples(seed=100 + seq))
    assert drain(victim), victim.stats
    assert rig.windows_of("victim") == 20
    assert w.stats.duplicates == 0


def test_forged_acks_delete_nothing(rig):
    edge = rig.edge("s", "m")
    attacker = rig.session()
    sniffed = []
    attacker.declare_subscriber(keys.window_key("s", "m", "p1"), lambda s: sniffed.append(s.payload.to_bytes()))
    time.sleep(0.5)
    for seq in range(40):  # no worker yet: nothing is acknowledged
        edge.publish("p1", fields(seq), samples(seed=seq))
    assert wait_until(lambda: len(sniffed) >= 40)
    epoch = decode_window(sniffed[0])[0].epoch
    assert epoch != 0, decode_window(sniffed[0])[0]
    ack = rig.raw_publisher(attacker, keys.ack_key("s", "m", "p1"), matched=True)
    from schemas.epoch import frame_digest
    from schemas.wire import AckFrame

    seqs = list(range(40))
    forged = [
        AckFrame(point="p1", seqs=seqs),                                     # the old format
        AckFrame(point="p1", seqs=seqs, epoch=0, digests=["0" * 32] * 40),   # guessed epoch
        AckFrame(point="p1", seqs=seqs, epoch=epoch, digests=["0" * 32] * 40),  # sniffed epoch, no digest
        AckFrame(point="p1", seqs=list(range(40, 80)), epoch=epoch,           # seqs never sent
                 digests=[frame_digest(f) for f in sniffed[:40]]),
        AckFrame(point="p2", seqs=[0], epoch=epoch, digests=[frame_digest(sniffed[0])]),  # point != key
    ]
    for a in forged:
        ack.put(a.model_dump_json())
    assert wait_until(lambda: (edge.flush_acks(), edge.stats.acks_ignored)[1] >= 40 * 4 + 1), edge.stats
    edge.flush_acks()
    assert edge.buffer.frames == 40 and edge.stats.acked == 0
    # the check can pass: an ack naming what was sent deletes exactly that window
    ack.put(AckFrame(point="p1", seqs=[7], epoch=epoch, digests=[frame_digest(sniffed[7])]).model_dump_json())
    assert wait_until(lambda: (edge.flush_acks(), edge.buffer.frames)[1] == 39)
    assert 7 not in edge.buffer.seqs("p1")
    # and a real worker's acks empty the buffer
    rig.start_worker()
    assert drain(edge), edge.stats
    # 39: window 7 was acknowledged by a peer that saw it and never reached the store. The digest
    # cannot stop an eavesdropper; the Zenoh ACL (only workers read windows) does (docs/security.md)
    assert rig.windows_of("m") == 39


def _flood(rig, count: int, session) -> float:
    pub = {}
    t = time.monotonic()
    for i in range(count):
        name = f"inv-{i}"
        key = keys.window_key("s", name, "p1")
        p = pub[key] = rig.raw_publisher(session, key)
        p.put(frame("s", name, "p1", 0, n=32, data=samples(32, seed=i)))
    for p in pub.values():
        p.undeclare()
    return time.monotonic() - t


def _arrived(seen, count: int, timeout: float = 30.0) -> tuple[int, float]:
    """(how many of ``count`` flood frames the worker counted, monotonic time of the last one). The
    router may drop the first sample of a just-declared publisher before its declaration is routed
    (zenoh logs "Route data with unknown scope"; seen in CI): the flood is 2000 fresh publishers, so
    the count is waited for, then nearly all of it required, not every frame."""
    deadline = time.monotonic() + timeout
    got, t_last = seen(), time.monotonic()
    while got != count and time.monotonic() < deadline:
        time.sleep(0.05)
        now = seen()
        if now != got:
            got, t_last = now, time.monotonic()
    assert got >= 0.95 * count, f"only {got} of {count} flood frames reached the worker"
    return got, t_last


@pytest.mark.parametrize("rig", [dict(register="known")], indirect=True)
def test_name_flood_creates_nothing_under_known(rig):
    with rig.sf() as s:
        register_machine(s, "s", "real", ["p1"])
        s.commit()
    w = rig.start_worker()
    edge = rig.edge("s", "real")
    attacker = rig.session()
    time.sleep(0.5)
    count = 2000
    _flood(rig, count, attacker)
    seen, _ = _arrived(lambda: w.admission.stats.unknown_machine, count)
    for seq in range(10):
        edge.publish("p1", fields(seq), samples(seed=seq))
    assert drain(edge), edge.stats
    assert rig.count(models.Machine) == 1 and rig.windows_of("real") == 10
    # a machine registered while the worker runs is served (the worker re-reads the store on a miss)
    late = rig.edge("s", "late")
    time.sleep(0.3)
    late.publish("p1", fields(0), samples(seed=0))
    assert wait_until(lambda: w.admission.stats.unknown_machine > seen)
    r = _cli(["register", "--db", str(rig.engine.url), "s/late/p1"])
    assert r.exit_code == 0 and "registered s/late/p1" in r.output, r.output
    assert drain(late), late.stats
    assert rig.windows_of("late") == 1 and rig.count(models.Machine) == 2


def test_register_refuses_unsafe_names(tmp_path):
    r = _cli(["register", "--db", f"sqlite:///{tmp_path / 'r.db'}", "s/ok", "s/a*b"])
    assert r.exit_code == 2 and "'a*b'" in r.output, r.output


@pytest.mark.parametrize("rig", [dict(register="auto", register_rate=5.0, register_burst=20)], indirect=True)
def test_name_flood_creates_at_most_the_rate_limit_under_auto(rig):
    w = rig.start_worker()
    attacker = rig.session()
    time.sleep(0.5)
    t0 = time.monotonic()
    count = 2000
    _flood(rig, count, attacker)
    _, t_last = _arrived(lambda: w.admission.stats.registered + w.admission.stats.rate_limited, count)
    elapsed = t_last - t0  # to the last flood frame counted (not to the end of the wait for lost ones)
    assert w.wait_idle(30)
    created = rig.count(models.Machine)
    assert created == w.admission.stats.registered
    print(f"auto: {created} of {count} invented machines created in {elapsed:.1f} s (limit 20 + 5/s)")
    assert created <= 20 + 5.0 * elapsed + 1, (created, elapsed)
    # every invented machine that got in was registered, and every refusal was the rate limit
    assert w.admission.stats.admitted == created and w.admission.stats.refused == w.admission.stats.rate_limited


def test_unsafe_names_are_refused_at_the_worker_and_never_acknowledged(rig):
    w = rig.start_worker()
    attacker = rig.session()
    acks = []
    attacker.declare_subscriber("pw/**/ack", lambda s: acks.append(str(s.key_expr)))
    time.sleep(0.5)
    rtl = "m\u202e1"
    cases = [
        (keys.window_key("s", "m", "p1"), frame("s", "*", "p1", 0)),     # header '*', honest-looking key
        ("pw/s/a/b/p1/win", frame("s", "a/b", "p1", 0)),                 # '/' splits the key
        (f"pw/s/{rtl}/p1/win", frame("s", rtl, "p1", 0)),                # right-to-left override
        (keys.window_key("s", "m", "p1"), frame("s", "m", "p1\n", 0)),   # trailing newline
    ]
    for key, f in cases:
        rig.raw_publisher(attacker, key).put(f)
    assert wait_until(lambda: w.admission.stats.refused == len(cases)), w.admission.stats
    assert w.admission.stats.bad_key == 2 and w.admission.stats.spoofed == 2
    time.sleep(0.3)
    assert rig.count(models.Machine) == 0 and acks == []
    for bad in ("*", "a/b", rtl, "p1\n", "", "x" * 65):
        with pytest.raises(ValueError):
            AgentConfig(site="s", machine=bad)


def test_edge_refuses_to_start_with_an_unsafe_name(tmp_path):
    r = _cli(["edge", "--source", "sim", "--site", "a/b", "--machine", "m", "--buffer", str(tmp_path / "b.sqlite"),
              "--connect", "tcp/127.0.0.1:9"])
    assert r.exit_code == 2, r.output
    assert "site name 'a/b'" in r.output
    assert not (tmp_path / "b.sqlite").exists()


def test_check_window_names_the_problem():
    h, x = decode_window(frame("s", "m", "p1", 0))
    assert check_window(h, x) is None
    assert "fs" in check_window(h.model_copy(update={"fs": float("inf")}), x)
    assert "fs" in check_window(h.model_copy(update={"fs": 1e-300}), x)
    assert "fs" in check_window(h.model_copy(update={"fs": 2e6}), x)
    assert "shape" in check_window(h.model_copy(update={"n": N + 1}), x)
    assert "64-bit" in check_window(h.model_copy(update={"t0_ns": 2**63 - 10}), x)
    assert "channel" in check_window(h.model_copy(update={"channels": ["x" * 17, "y"]}), x)


def _poison(seq: int) -> list[bytes]:
    """fs Infinity, fs 1e-300, n inconsistent with the sample block, and n inconsistent with the
    channels: each one frame."""
    base = dict(version=1, site="s", machine="bad", point="p1", seq=seq, t0_ns=1, n=N, channels=["x", "y"],
                units=["m", "m"], speed_rpm=1.0)
    body = samples(seed=seq).astype("<f4").tobytes()
    return [raw_frame(dict(base, fs=float("inf")), body), raw_frame(dict(base, fs=1e-300), body),
            raw_frame(dict(base, fs=FS, n=N - 3), body), raw_frame(dict(base, fs=FS, channels=["x"], units=["m"]), body)]


@pytest.mark.parametrize("per_edge", [30, pytest.param(150, marks=pytest.mark.slow)])
def test_poison_frames_cost_only_themselves(rig, per_edge):
    w = rig.start_worker()
    edges = [rig.edge("s", f"good-{i}") for i in range(3)]
    attacker = rig.session()
    bad = rig.raw_publisher(attacker, keys.window_key("s", "bad", "p1"), matched=True)
    stop = threading.Event()
    sent = []

    def poison():  # 20 bad frames per second
        seq = 0
        while not stop.is_set():
            for f in _poison(seq):
                bad.put(f)
                sent.append(1)
            seq += 1
            stop.wait(4 / 20)

    th = threading.Thread(target=poison, daemon=True)
    th.start()
    try:
        # the valid windows go out while the poison flows: it has started before them and goes on
        # until at least 20 bad frames are out, however fast this machine publishes
        assert wait_until(lambda: len(sent) >= 8, 60)
        for seq in range(per_edge):
            for e in edges:
                e.publish("p1", fields(seq), samples(seed=seq))
            time.sleep(0.02)
        assert all(drain(e) for e in edges), [e.stats for e in edges]
        assert wait_until(lambda: len(sent) >= 20, 60)
    finally:
        stop.set()
        th.join()
    assert len(sent) >= 20
    for i in range(3):
        assert rig.windows_of(f"good-{i}") == per_edge
    assert rig.windows_of("bad") == 0
    assert wait_until(lambda: w.admission.stats.invalid + w.admission.stats.malformed == len(sent)), w.admission.stats
    assert w.stats.failed == 0


def test_a_bad_frame_in_a_batch_is_dropped_alone_and_all_nan_windows_are_not_ok(rig):
    w = rig.start_worker()
    nan = frame("s", "m", "p1", 2, data=np.full((2, N), np.nan))
    out = w.process_batch([frame("s", "m", "p1", 0), _poison(9)[0], frame("s", "m", "p1", 1), nan])
    assert out == [True, None, True, True]
    assert w.admission.stats.invalid == 1  # the fs = Infinity frame decodes, then check_window refuses it
    with rig.sf() as s:
        rows = {r.seq: r for r in s.query(models.Window)}
    assert rows[2].ok is False and Quality.nan.value in rows[2].quality
    assert rows[0].ok and rows[1].ok
