"""identify_frame: the one frame identifier of worker and edge, and its carry / reset rule.

Each case is checked against identify_window called by hand with the state the rule says the
window continues (the state of the window before it, or a fresh one), so a wrong carry decision
shows as different poles."""
from __future__ import annotations

import numpy as np
import pytest

from polewatch.commands.edge import make_identifier
from schemas.wire import Quality, TransientState, WindowHeader
from service.ident import IdentConfig, identify_frame, identify_frames, identify_window
from service.ident.frame import identify_each

from .simdata import ar2

FS, N = 512.0, 256
CFG = IdentConfig(order=2, harmonics=2, forgetting=0.99, reset_on_transient=True)


def _data(seed: int) -> np.ndarray:
    y = ar2(np.random.default_rng(seed), (2, N), fs=FS)
    angle = np.mod(np.arange(N) * 2 * np.pi * 25.0 / FS + seed, 2 * np.pi)
    return np.vstack([y, angle]).astype(np.float32)   # what decode_window hands over


def _header(seq: int, run: str | None = "r1", point: str = "p1", quality=()) -> WindowHeader:
    return WindowHeader(site="s", machine="m", point=point, seq=seq, t0_ns=10**18 + seq * 500_000_000, fs=FS, n=N,
                        channels=["x", "y", "angle"], units=["m", "m", "rad"], speed_rpm=1500.0,
                        state=TransientState.startup, quality=list(quality), run_id=run)


def _by_hand(data: np.ndarray, state=None):
    est, st = identify_window(data[:2].astype(np.float64), FS, angle=data[2].astype(np.float64), config=CFG,
                              state=state)
    return [(e.order, [p.model_dump() for p in e.poles]) for e in est], st


def _poles(frames) -> list:
    return [(f.order, [p.model_dump() for p in f.poles]) for f in frames]


def test_frames_carry_the_header_fields_and_t1():
    frames = identify_frame(_header(0), _data(0), CFG, {})
    assert [f.channel for f in frames] == ["x", "y"]
    f = frames[0]
    assert (f.site, f.machine, f.point, f.seq, f.t0_ns) == ("s", "m", "p1", 0, 10**18)
    assert f.t1_ns == 10**18 + round(N / FS * 1e9) == _header(0).t1_ns
    assert f.order == 2 and f.poles


def test_the_next_window_of_the_run_continues_the_carried_state():
    d0, d1 = _data(0), _data(1)
    carries: dict = {}
    identify_frame(_header(0), d0, CFG, carries)
    got = _poles(identify_frame(_header(1), d1, CFG, carries))
    p0, st = _by_hand(d0)
    assert got == _by_hand(d1, st)[0]
    assert got != _by_hand(d1)[0]   # the case can tell carried from fresh


@pytest.mark.parametrize("second", [_header(2), _header(1, run="r2")], ids=["gap", "new run"])
def test_a_gap_or_a_new_run_starts_fresh(second):
    d0, d1 = _data(0), _data(1)
    carries: dict = {}
    identify_frame(_header(0), d0, CFG, carries)
    assert _poles(identify_frame(second, d1, CFG, carries)) == _by_hand(d1)[0]


def test_a_new_run_continues_when_reset_on_transient_is_off():
    cfg = IdentConfig(order=2, harmonics=2, forgetting=0.99, reset_on_transient=False)
    d0, d1 = _data(0), _data(1)
    carries: dict = {}
    identify_frame(_header(0), d0, cfg, carries)
    got = _poles(identify_frame(_header(1, run="r2"), d1, cfg, carries))
    _, st = identify_window(d0[:2].astype(float), FS, angle=d0[2].astype(float), config=cfg)
    est, _ = identify_window(d1[:2].astype(float), FS, angle=d1[2].astype(float), config=cfg, state=st)
    assert got == [(e.order, [p.model_dump() for p in e.poles]) for e in est]


def test_a_replayed_window_is_identified_fresh_and_leaves_the_carried_state_alone():
    d = [_data(s) for s in range(3)]
    carries: dict = {}
    identify_frame(_header(0), d[0], CFG, carries)
    identify_frame(_header(1), d[1], CFG, carries)
    replay = identify_frame(_header(0), d[0], CFG, carries)   # an old seq again
    assert _poles(replay) == _by_hand(d[0])[0]
    third = _poles(identify_frame(_header(2), d[2], CFG, carries))
    _, s0 = _by_hand(d[0])
    _, s1 = _by_hand(d[1], s0)
    assert third == _by_hand(d[2], s1)[0]   # as if the replay had not happened


def test_a_not_ok_window_is_not_identified_and_the_next_one_starts_fresh():
    d = [_data(s) for s in range(3)]
    carries: dict = {}
    identify_frame(_header(0), d[0], CFG, carries)
    bad = identify_frame(_header(1, quality=[Quality.clipping]), d[1], CFG, carries)
    assert [(f.order, f.poles) for f in bad] == [(0, []), (0, [])]
    assert _poles(identify_frame(_header(2), d[2], CFG, carries)) == _by_hand(d[2])[0]
    # an informational flag does not make a window not-OK
    replayed = identify_frame(_header(3, quality=[Quality.replayed]), d[0], CFG, carries)
    assert all(f.order == 2 for f in replayed)


def test_batched_identification_equals_frame_after_frame():
    """Several points, a point twice in one batch, a gap, a replay and a new run in one call."""
    seqs = [("p1", 0, "r1"), ("p2", 0, "r1"), ("p1", 1, "r1"), ("p2", 2, "r1"), ("p1", 2, "r1"), ("p1", 1, "r1"),
            ("p3", 5, "r1"), ("p3", 6, "r2"), ("p1", 3, "r1")]
    windows = [(_header(seq, run, point), _data(i)) for i, (point, seq, run) in enumerate(seqs)]
    each: dict = {}
    many: dict = {}
    a = identify_each(windows[:4], CFG, each) + identify_each(windows[4:], CFG, each)
    b = identify_frames(windows[:4], CFG, many) + identify_frames(windows[4:], CFG, many)
    assert [f.model_dump() for fs in b for f in fs] == [f.model_dump() for fs in a for f in fs]
    assert {k: v.seq for k, v in many.items()} == {k: v.seq for k, v in each.items()} == {
        ("s", "m", "p1", 0): 3, ("s", "m", "p2", 0): 2, ("s", "m", "p3", 0): 6}


def test_a_new_edge_epoch_starts_afresh():
    """An edge with a new buffer file (new epoch) numbers from seq 0 again: its windows neither
    continue nor overwrite the old incarnation's carried state (issue #18)."""
    carries: dict = {}
    for seq in range(3):
        identify_frame(_header(seq), _data(seq), CFG, carries)
    new = _header(0).model_copy(update={"epoch": 7})
    got = identify_frame(new, _data(10), CFG, carries)
    fresh = identify_frame(_header(0), _data(10), CFG, {})
    assert [f.model_dump() for f in got] == [f.model_dump() for f in fresh]
    assert carries[("s", "m", "p1", 0)].seq == 2 and carries[("s", "m", "p1", 7)].seq == 0


def test_the_edge_identifier_is_identify_frame():
    ident = make_identifier(order=2, harmonics=2, forgetting=0.99)
    carries: dict = {}
    for seq, run in ((0, "r1"), (1, "r1"), (2, "r2"), (4, "r2"), (5, "r2")):
        h, d = _header(seq, run), _data(seq)
        assert [f.model_dump() for f in ident(h, d)] == [f.model_dump() for f in identify_frame(h, d, CFG, carries)]
