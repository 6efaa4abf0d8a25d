"""Order vectors in the stream (issue #16), over real Zenoh on loopback, SQLite and PostgreSQL.

A simulated startup of rig seed-a (service.physics, 0 -> 4000 rpm in 120 s) goes through the real
edge front end (keyphasor -> angle, capture -> run id) and the worker. Known answers: the stored 1X
amplitude peaks at the rig's first critical speed (Campbell diagram: where the first forward mode
meets 1X, 2242 rpm), its phase lag grows by ~90 deg up to the peak and ~180 deg across it, and away
from the critical the stored vectors are the model's steady-state unbalance response
(service.physics.unbalance_response, amplitude and phase). Also: every stored window with an angle
carries orders 1 and 2 of x and y, in its own transaction; a resend writes nothing twice; a window
without an angle channel gets none; a flagged window's rows say ok=False; runout is learned."""
from __future__ import annotations

import numpy as np
import pytest
import zenoh
from sqlalchemy import func, select

from edge.pipeline import Frontend
from edge.sources.base import Chunk
from schemas import keys
from schemas.wire import Quality, TransientState, WindowHeader, encode_window
from service import physics
from service.ident import IdentConfig
from service.store import models as m
from service.store.orders import bode_series, get_runouts
from service.worker import BatchedSink, Worker, worker_path
from service.worker.decimate import phase
from tests.helpers.store import Session, db_url, engine  # noqa: F401 (fixtures: both databases)
from tests.helpers.wait import wait_until

FS, SIZE = 512.0, 512
T0 = 1_800_000_000_000_000_000
IDENT = IdentConfig(order=2, harmonics=2, forgetting=0.998)


def first_critical_rpm(rig: str = "seed-a") -> float:
    """Where the first forward mode of the Campbell diagram meets the 1X line [rpm]."""
    c = physics.campbell(rig, speeds_rpm=np.linspace(0, 4000, 33))
    k = int(np.flatnonzero(c.forward[0])[0])  # the lowest forward mode
    gap = c.freq_hz[:, k] - c.speed_rpm / 60.0
    i = int(np.flatnonzero(np.diff(np.sign(gap)))[0])
    return float(np.interp(0.0, [gap[i + 1], gap[i]], [c.speed_rpm[i + 1], c.speed_rpm[i]]))


@pytest.fixture(scope="module")
def startup_frames() -> list[bytes]:
    rec = physics.simulate_run("seed-a", "startup", rpm_max=4000.0, duration=120.0, fs=FS, seed=1, noise=0.02)
    fe = Frontend(FS, machine="m1", start_ns=T0, size=SIZE)
    drafts = []
    for i in range(0, rec.x.size, SIZE):
        drafts += fe.feed(Chunk(rec.x[i:i + SIZE], rec.y[i:i + SIZE], rec.key[i:i + SIZE]))
    drafts += fe.flush()
    return [encode_window(WindowHeader(**d.header_fields("plant", "m1", "de", seq)), d.samples)
            for seq, d in enumerate(drafts) if d.keep]


@pytest.fixture
def sessions(Session):  # noqa: F811 (the imported fixture)
    """The store's session factory on SQLite, then on PostgreSQL (tests/helpers/store.py)."""
    return Session


def test_stored_1x_of_a_simulated_startup_peaks_at_the_first_critical(bus, sessions, startup_frames):
    hub, edge = bus
    worker = Worker(hub, BatchedSink(sessions), ident=IDENT).start()
    try:
        pub = edge.declare_publisher(keys.window_key("plant", "m1", "de"),
                                     congestion_control=zenoh.CongestionControl.BLOCK)
        assert wait_until(lambda: pub.matching_status.matching, 60), "the worker's subscription never arrived"
        for f in startup_frames:
            pub.put(f)
        assert wait_until(lambda: worker.stats.stored >= len(startup_frames), 120), worker.stats
        assert worker.wait_idle()
    finally:
        worker.stop()
    with sessions() as s:
        speeds = dict(s.execute(select(m.Window.id, m.Window.speed_rpm)).all())
        n_win = len(speeds)
        per_window = dict(s.execute(select(m.WindowOrder.window_id, func.count())
                                    .group_by(m.WindowOrder.window_id)).all())
        run_id = s.scalar(select(m.Run.id))
        x = bode_series(s, run_id, channel="x", order=1)
        y = bode_series(s, run_id, channel="y", order=1)
    assert n_win == len(startup_frames)
    # every window that turned >= 2 times (> 120 rpm in a 1 s window) has x, y at 1X and 2X; the first
    # few, from standstill, turned less and have none
    assert set(per_window.values()) == {4}
    assert {w for w, rpm in speeds.items() if rpm > 150.0} <= set(per_window) and len(per_window) >= n_win - 6
    crit = first_critical_rpm()
    assert crit == pytest.approx(2242.0, rel=0.01)
    for series in (x, y):
        rpm = np.array([p.speed_rpm for p in series.points])
        amp = np.array([p.amp_m for p in series.points])
        lag = np.degrees(np.unwrap(np.radians([p.phase_deg for p in series.points])))
        peak = int(np.argmax(amp))
        assert rpm[peak] == pytest.approx(crit, rel=0.03), (rpm[peak], crit)
        below = np.median(lag[(rpm > 0.75 * crit) & (rpm < 0.9 * crit)])
        above = np.median(lag[(rpm > 1.3 * crit) & (rpm < 1.7 * crit)])
        # the peak window is within +-1.5 % of the critical, where the lag passes 45..135 deg (zeta 0.0066)
        assert 45.0 < lag[peak] - below < 150.0, (lag[peak], below)
        assert above - below == pytest.approx(180.0, abs=20.0)
    # away from the critical the stored vectors are the model's steady unbalance response
    rpm = np.array([p.speed_rpm for p in x.points])
    h = np.array([complex(p.re_m, p.im_m) for p in x.points])
    _, X, _ = physics.unbalance_response("seed-a", speeds_rpm=rpm)
    away = (np.abs(rpm / crit - 1) > 0.08) & (rpm > 0.6 * crit)
    assert away.sum() > 40
    assert np.median(np.abs(np.abs(h[away]) / np.abs(X[away]) - 1)) < 0.1
    assert np.median(np.abs(np.angle(h[away] / X[away], deg=True))) < 10.0


def frame(seq: int, rpm: float, *, angle: bool = True, quality=(), rng=None,
          state: TransientState = TransientState.startup) -> bytes:
    rng = rng or np.random.default_rng(seq)
    t = np.arange(SIZE) / FS
    theta = 2 * np.pi * rpm / 60 * t
    x = 1e-6 * np.cos(theta - 0.5) + 1e-8 * rng.standard_normal(SIZE)
    y = 1e-6 * np.sin(theta - 0.5) + 1e-8 * rng.standard_normal(SIZE)
    chans = ["x", "y", "angle"] if angle else ["x", "y"]
    data = np.vstack([x, y, np.mod(theta, 2 * np.pi)] if angle else [x, y])
    h = WindowHeader(site="s1", machine="m1", point="p1", seq=seq, t0_ns=T0 + seq * 1_000_000_000, fs=FS, n=SIZE,
                     channels=chans, units=["m", "m", "rad"][:len(chans)], speed_rpm=rpm, quality=list(quality),
                     state=state)
    return encode_window(h, data)


@pytest.mark.parametrize("path", ["fast", "legacy"])
def test_both_sinks_write_orders_once_per_new_window_and_learn_runout(sessions, path):
    class NoBus:  # the bus is not what this test is about (the test above runs real Zenoh)
        def declare_publisher(self, key, **_):
            return type("P", (), {"put": lambda self, payload: None})()

    worker = Worker(NoBus(), ident=IDENT, **worker_path(path, sessions))
    frames = [frame(0, 300.0), frame(1, 400.0), frame(2, 500.0, quality=[Quality.clipping]), frame(3, 3000.0),
              frame(4, 3000.0, angle=False)]
    assert worker.process_batch(frames) == [True] * 5
    assert worker.process_batch(frames[:2]) == [False, False]  # resends: nothing written twice
    with sessions() as s:
        rows = s.execute(select(m.Window.seq, m.WindowOrder.channel, m.WindowOrder.order_n, m.WindowOrder.ok,
                                m.WindowOrder.amp_m, m.WindowOrder.phase_rad, m.WindowOrder.run_id)
                         .join(m.Window, m.Window.id == m.WindowOrder.window_id)).all()
        ro = get_runouts(s, s.scalar(select(m.Machine.id)))
    by_seq: dict[int, list] = {}
    for r in rows:
        by_seq.setdefault(r.seq, []).append(r)
    assert sorted(by_seq) == [0, 1, 2, 3]  # no angle channel, no vectors
    assert all(len(v) == 4 for v in by_seq.values())
    assert [r.ok for r in by_seq[2]] == [False] * 4 and all(r.ok for r in by_seq[3])
    one = [r for r in by_seq[3] if r.order_n == 1]
    assert all(r.amp_m == pytest.approx(1e-6, rel=1e-3) for r in one)
    lag = {r.channel: np.degrees(r.phase_rad) for r in one}
    assert lag["x"] == pytest.approx(np.degrees(0.5), abs=0.5) and lag["y"] == pytest.approx(np.degrees(0.5) + 90, abs=0.5)
    x1 = next(i for i in ro.items if (i.channel, i.order) == ("x", 1))
    assert (x1.source, x1.n) == ("learned", 2)  # seq 0 and 1; the clipped one and 3000 rpm are not slow roll
    assert x1.amp_m == pytest.approx(1e-6, rel=1e-3) and x1.speed_rpm == pytest.approx(350.0)


def test_batched_and_reference_sinks_write_the_same_order_rows(db_pair):
    """The batched fit (chunks of windows) and the reference path (window by window) agree row by row."""
    class NoBus:
        def declare_publisher(self, key, **_):
            return type("P", (), {"put": lambda self, payload: None})()

    rng = np.random.default_rng(7)
    frames = [frame(i, rpm, rng=rng) for i, rpm in enumerate(np.linspace(250.0, 4000.0, 40))]
    gap = WindowHeader(site="s1", machine="m1", point="p1", seq=40, t0_ns=T0 + 40 * 10**9, fs=FS, n=SIZE,
                       channels=["x", "y", "angle"], units=["m", "m", "rad"], speed_rpm=1200.0, quality=[Quality.nan],
                       state=TransientState.startup)
    data = np.vstack([np.cos(np.arange(SIZE) * 0.1) * 1e-6, np.sin(np.arange(SIZE) * 0.1) * 1e-6,
                      np.mod(np.arange(SIZE) * 0.1, 2 * np.pi)])
    data[0, 100:120] = np.nan  # a window with a gap goes through the one-window fit on both paths
    frames.append(encode_window(gap, data))
    dumps = []
    for path, sf in zip(("fast", "legacy"), db_pair):
        w = Worker(NoBus(), ident=IDENT, **worker_path(path, sf))
        for i in range(0, len(frames), 13):
            assert all(w.process_batch(frames[i:i + 13]))
        with sf() as s:
            dumps.append(s.execute(select(m.Window.seq, m.WindowOrder.channel, m.WindowOrder.order_n, m.WindowOrder.ok,
                                          m.WindowOrder.re, m.WindowOrder.im, m.WindowOrder.amp_sd,
                                          m.WindowOrder.speed_rpm)
                                   .join(m.Window, m.Window.id == m.WindowOrder.window_id)
                                   .order_by(m.Window.seq, m.WindowOrder.channel, m.WindowOrder.order_n)).all())
            dumps.append(sorted((o.channel, o.order_n, o.n, round(o.re, 15), round(o.im, 15))
                                for o in s.scalars(select(m.Runout))))
    fast, fast_ro, ref, ref_ro = dumps
    assert len(fast) == 41 * 4 and [r[:4] for r in fast] == [r[:4] for r in ref]
    for a, b in zip(fast, ref):
        assert a[4:] == pytest.approx(b[4:], rel=1e-9, abs=1e-18)
    assert fast_ro == ref_ro and len(fast_ro) == 4
    assert [r.ok for r in fast if r.seq == 40] == [False] * 4


def test_steady_windows_keep_vectors_every_nth_transients_always(sessions):
    """Order vectors of every startup/coastdown window, of a steady window one in 10 per point: the
    seqs with (seq + the point's phase) % 10 == 0 (service.worker.orders.OrdersConfig.steady_every)."""
    class NoBus:
        def declare_publisher(self, key, **_):
            return type("P", (), {"put": lambda self, payload: None})()

    worker = Worker(NoBus(), ident=IDENT, **worker_path("fast", sessions))
    steady = TransientState.steady
    first = 10 - phase("s1", "m1", "p1", 10)  # the point's first kept steady seq >= 1
    picked = (first - 1, first, first + 1, first + 10)
    frames = [frame(seq, 3000.0, state=steady) for seq in picked]
    frames += [frame(first + 11, 3000.0, state=TransientState.coastdown)]
    assert worker.process_batch(frames) == [True] * 5
    with sessions() as s:
        seqs = set(s.scalars(select(m.Window.seq).join(m.WindowOrder, m.WindowOrder.window_id == m.Window.id)))
    assert seqs == {first, first + 10, first + 11}
