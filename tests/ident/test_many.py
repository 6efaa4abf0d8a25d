"""identify_many (the worker's batched path) gives identify_window's numbers bit for bit, hands the
configurations it cannot stack to identify_window, refuses malformed input before touching a state,
and its compiled parts (stacked statistics update, unwrapped turn, Pole constructor) equal their
references."""
from __future__ import annotations

import math

import numpy as np
import pytest

from schemas.poles import Pole
from service.ident import IdentConfig, identify_window, rls
from service.ident._kernels import unwrapped_turn
from service.ident.estimates import make_pole
from service.ident.many import identify_many, stackable
from service.ident.tracking import _as_cov

FS, N = 512.0, 512


def ar2(rng, zeta: float, f: float, n: int = N, fs: float = FS) -> np.ndarray:
    r, th = np.exp(-zeta * 2 * np.pi * f / fs), 2 * np.pi * f * np.sqrt(1 - zeta**2) / fs
    e = rng.standard_normal((2, n + 200)) * 1e-6
    y = np.zeros_like(e)
    for t in range(2, n + 200):
        y[:, t] = 2 * r * np.cos(th) * y[:, t - 1] - r * r * y[:, t - 2] + e[:, t]
    return y[:, 200:]


def load(seed: int = 0, points: int = 11, windows: int = 5):
    """Per window a list over points of (y, fs, angle): modes, speeds, and every bad case."""
    rng = np.random.default_rng(seed)
    out = []
    for s in range(windows):
        row = []
        for k in range(points):
            f, rot = 30.0 + 7 * k, 20.0 + k
            fs = 256.0 if k == 9 else FS
            y = ar2(rng, 0.02 + 0.01 * (s % 3), f, fs=fs) + 0.3e-6 * np.cos(2 * np.pi * rot * np.arange(N) / fs)
            angle = np.mod(2 * np.pi * rot * np.arange(N) / fs, 2 * np.pi)
            if k == 1 and s == 2:
                y[0, 100] = np.nan                           # a non-finite channel
            if k == 2 and s == 3:
                y[1] = 1e-6                                  # a flat channel
            if k == 3:
                angle = np.zeros(N)                          # shaft not turning: plain AR
            if k == 4 and s >= 1:
                angle[50:60] = np.nan                        # unknown angle rows
            if k == 5:
                angle = None                                 # no keyphasor at all
            if k == 6:
                angle = np.cumsum(np.full(N, 2 * np.pi * (5 + s) / FS))   # cumulative angle
            if k == 7 and s == 3:
                y[0, 7] = 1e200                              # statistics overflow
            if k == 8:
                y = np.vstack([y, y[:1] * 0.5 + 1e-7])       # three channels
            if k == 0 and s == 3:
                y = y[:1]                                    # the point's channel list changed
            if k == 10:
                y, angle = y[:, :1], angle[:1]               # one-sample windows
            row.append((y, fs, angle))
        out.append(row)
    return out


def same_estimates(a, b) -> None:
    assert len(a) == len(b)
    for ea, eb in zip(a, b):
        assert (ea.ok, ea.reason, ea.order, ea.stable) == (eb.ok, eb.reason, eb.order, eb.stable)
        assert [p.model_dump() for p in ea.poles] == [p.model_dump() for p in eb.poles]   # exact floats
        assert ea.real_poles == eb.real_poles
        assert (ea.sigma2 == eb.sigma2 or (math.isnan(ea.sigma2) and math.isnan(eb.sigma2)))
        assert (ea.speed_rpm == eb.speed_rpm or (math.isnan(ea.speed_rpm) and math.isnan(eb.speed_rpm)))
        assert (ea.theta is None) == (eb.theta is None)
        if ea.theta is not None:
            np.testing.assert_array_equal(ea.theta, eb.theta)


def same_states(a, b) -> None:
    for f in ("R", "R2", "sw", "sw2", "rows", "tail", "tail_ok"):
        x, y = getattr(a.ewls, f), getattr(b.ewls, f)
        assert (x is None) == (y is None)
        if x is not None:
            np.testing.assert_array_equal(x, y)
    assert a.windows == b.windows
    assert [[(t.id, t.x, t.c, t.harmonic, t.missed) for t in tr.tracks] for tr in a.trackers] == \
           [[(t.id, t.x, t.c, t.harmonic, t.missed) for t in tr.tracks] for tr in b.trackers]


@pytest.mark.parametrize("config", [
    IdentConfig(order=2, harmonics=2, forgetting=0.99),                 # the cluster's workers
    IdentConfig(order=4, harmonics=0, forgetting=1.0),
    IdentConfig(order=3, harmonics=1, forgetting=0.995, intercept=False, track=False),
    IdentConfig(order=2, harmonics=2, forgetting=0.99, harmonic_lags=2),   # falls through to identify_window
])
def test_identify_many_equals_identify_window_bit_for_bit(config):
    data = load()
    ref_states, many_states = [None] * 11, [None] * 11
    reasons = []
    for row in data:
        ref = []
        for k, (y, fs, angle) in enumerate(row):
            est, ref_states[k] = identify_window(y, fs, angle=angle, config=config, state=ref_states[k])
            ref.append(est)
        got = identify_many([(y, fs, angle, many_states[k]) for k, (y, fs, angle) in enumerate(row)], config)
        for k, (est, st) in enumerate(got):
            many_states[k] = st
            same_estimates(est, ref[k])
            same_states(st, ref_states[k])
        reasons += [e.reason for est in ref for e in est if not e.ok]
    assert sum(e.ok and len(e.poles) > 0 for est in ref for e in est) >= 10
    for kind in ("non-finite", "flat", "overflowed"):
        assert any(kind in r for r in reasons), kind


def test_batches_of_any_composition_give_the_same_numbers():
    """The same windows in one call, one by one, or split unevenly: a window's result does not
    depend on the others of its call (some with never-excited harmonic columns, some not)."""
    cfg = IdentConfig(order=2, harmonics=2, forgetting=0.99)
    data = load(1, windows=3)
    runs = []
    for split in ((11,), (1,) * 11, (3, 4, 4), (2, 9)):
        states, res = [None] * 11, []
        for row in data:
            b = 0
            for n in split:
                got = identify_many([(y, fs, a, states[k]) for k, (y, fs, a) in enumerate(row[b:b + n], b)], cfg)
                for k, (est, st) in enumerate(got, b):
                    states[k] = st
                    res.append(est)
                b += n
        runs.append((res, states))
    for res, states in runs[1:]:
        for a, b in zip(res, runs[0][0]):
            same_estimates(a, b)
        for a, b in zip(states, runs[0][1]):
            same_states(a, b)


def test_a_state_moves_between_the_batched_and_the_per_window_path():
    cfg = IdentConfig(order=2, harmonics=2, forgetting=0.99)
    data = load(2, points=3, windows=4)
    ref, mixed = [None] * 3, [None] * 3
    for s, row in enumerate(data):
        want = []
        for k, (y, fs, a) in enumerate(row):
            est, ref[k] = identify_window(y, fs, angle=a, config=cfg, state=ref[k])
            want.append(est)
        if s % 2:
            got = [identify_window(y, fs, angle=a, config=cfg, state=mixed[k]) for k, (y, fs, a) in enumerate(row)]
        else:
            got = identify_many([(y, fs, a, mixed[k]) for k, (y, fs, a) in enumerate(row)], cfg)
        for k, (est, st) in enumerate(got):
            mixed[k] = st
            same_estimates(est, want[k])


@pytest.mark.parametrize("match", ["angle", "fs", "two windows"])
def test_malformed_input_or_a_state_passed_twice_is_refused_before_any_state_is_touched(match):
    cfg = IdentConfig(order=2, harmonics=2, forgetting=0.99)
    row = load(3, points=2, windows=1)[0]
    states = [identify_window(y, fs, angle=a, config=cfg)[1] for y, fs, a in row]
    before = [st.ewls.R.copy() for st in states]
    y, _, a = row[1]
    second = {"angle": (y, FS, np.zeros(5), states[1]),      # an angle of the wrong length
              "fs": (y, -1.0, a, states[1]),
              "two windows": (y, FS, a, states[0])}[match]   # the first window's state again
    with pytest.raises(ValueError, match=match):
        identify_many([(row[0][0], FS, row[0][2], states[0]), second], cfg)
    for st, R in zip(states, before):
        np.testing.assert_array_equal(st.ewls.R, R)
        assert st.windows == 1


def test_configurations_it_cannot_stack_fall_through_to_identify_window_unchanged():
    cfg = IdentConfig(order="auto", max_order=6)
    assert not stackable(cfg) and stackable(IdentConfig(order=2))
    row = load(1, windows=1)[0]
    got = identify_many([(y, fs, a, None) for y, fs, a in row], cfg)
    for (est, st), (y, fs, a) in zip(got, row):
        ref, ref_state = identify_window(y, fs, angle=a, config=cfg)
        same_estimates(est, ref)
        assert st.windows == ref_state.windows == 1


@pytest.mark.parametrize("lam", [1.0, 0.99])
def test_update_stacked_equals_update_window_by_window(lam):
    rng = np.random.default_rng(4)
    W, C, p, K = 7, 2, 3, 2
    E = 1 + 2 * K
    ys = [rng.standard_normal((C, N)) * 1e-6 for _ in range(W)]
    ys[2][1, 40] = np.inf
    xs = [rls.exogenous(rng.uniform(0, 50, N), N, K, True) for _ in range(W)]
    xs[4] = np.zeros((N, E))
    xs[4][:, 0] = 1.0

    def fresh(i):
        st = rls.new_state(C, p, E, lam)
        if i % 2:   # carry some history: statistics and a valid lag tail
            rls.update(st, rng.standard_normal((C, N)) * 1e-6, rls.exogenous(rng.uniform(0, 50, N), N, K, True))
        return st

    singles = [fresh(i) for i in range(W)]
    stacked = rls.EwlsState(p=p, n_exo=E, lam=lam, **{
        f: None if getattr(singles[0], f) is None else np.concatenate([getattr(s, f) for s in singles])
        for f in ("R", "R2", "sw", "sw2", "rows", "tail", "tail_ok")})
    good = rls.update_stacked(stacked, np.concatenate(ys), np.stack(xs, axis=2), C)
    for k, (st, y, x) in enumerate(zip(singles, ys, xs)):
        g = rls.update(st, y, x)
        s = slice(k * C, (k + 1) * C)
        np.testing.assert_array_equal(good[s], g)
        for f in ("R", "R2", "sw", "sw2", "rows", "tail", "tail_ok"):
            if getattr(st, f) is not None:
                np.testing.assert_array_equal(getattr(stacked, f)[s], getattr(st, f))
    assert not good[2 * C + 1] and good.sum() == W * C - 1
    with pytest.raises(ValueError, match="do not fit"):
        rls.update_stacked(stacked, np.concatenate(ys), np.stack(xs, axis=2)[:, :, :3], C)


def test_kernel_update_still_equals_the_numpy_reference():
    """rls.update's compiled path (gram_many, one window) against its batched-matmul path."""
    rng = np.random.default_rng(5)
    for lam in (1.0, 0.995):
        a, b = rls.new_state(3, 2, 5, lam), rls.new_state(3, 2, 5, lam)
        for k in range(3):
            y = rng.standard_normal((3, N))
            x = rls.exogenous(rng.uniform(0, 40, N), N, 2, True)
            row_ok = rng.random(N) > 0.05 if k == 1 else None
            ga = rls.update(a, y, x, row_ok=row_ok, use_kernel=True)
            gb = rls.update(b, y, x, row_ok=row_ok, use_kernel=False)
            np.testing.assert_array_equal(ga, gb)
            np.testing.assert_allclose(a.R, b.R, rtol=1e-12, atol=1e-12)


def test_unwrapped_turn_equals_numpy_unwrap():
    rng = np.random.default_rng(6)
    t = np.arange(N) / FS
    rows = []
    for i in range(300):
        a = 2 * np.pi * rng.uniform(-80, 80) * t + rng.uniform(0, 100)
        kind = i % 5
        if kind == 0:
            a = np.mod(a, 2 * np.pi)
        elif kind == 1:
            a = np.mod(a, 2 * np.pi) - np.pi
        elif kind == 2:
            a = np.mod(a + rng.normal(0, 1.5, N), 2 * np.pi)   # steps near +-pi
        elif kind == 3:
            a = np.round(np.mod(a, 2 * np.pi) / (np.pi / 4)) * (np.pi / 4)   # exactly +-pi steps
        rows.append(a)
    A = np.array(rows)
    turn = unwrapped_turn(A)
    for k in range(len(A)):
        u = np.unwrap(A[k])
        assert turn[k] == u[-1] - u[0]
    assert np.abs(turn).max() > 100


def test_pole_constructor_builds_what_model_construct_builds():
    d = dict(f_hz=44.1, zeta=0.031, re=0.85, im=0.5, f_sd=0.7, zeta_sd=0.002,
             cov_z=[[1e-4, 2e-6], [2e-6, 9e-5]], cov_fz=[[0.5, -4e-4], [-4e-4, 3e-4]])
    a = make_pole(7, 2, dict(d))
    b = Pole.model_construct(mode=7, harmonic=2, **d)
    assert list(vars(a).items())[1:] == list(vars(b).items())[1:] and a.mode == b.mode == 7
    assert a.model_fields_set == b.model_fields_set
    assert a.model_dump_json() == b.model_dump_json()
    assert Pole.model_validate_json(a.model_dump_json()) == a == b


def test_as_cov_accepts_arrays_and_lists():
    c = np.array([[1.0, np.nan], [np.inf, 2.0]])
    assert _as_cov(c) == [[1.0, 0.0], [0.0, 2.0]]
    assert _as_cov(c.tolist()) == [[1.0, 0.0], [0.0, 2.0]]
    assert _as_cov(((1.0, 2.0), (3.0, 4.0))) == [[1.0, 2.0], [3.0, 4.0]]


def test_tracker_shortcut_takes_the_general_paths_decisions():
    """ModeTracker.assign's one-pole shortcut against its general path on a random walk of poles
    that sometimes jump out of the gate, vanish, and return."""
    from service.ident.tracking import ModeTracker

    class General(ModeTracker):
        _shortcut = False

    rng = np.random.default_rng(7)
    a, b = ModeTracker(), General()
    f, z = 44.0, 0.03
    for step in range(400):
        r = rng.random()
        if r < 0.1:
            f = rng.uniform(10, 100)       # a jump: outside the gate, a new track
        f += rng.normal(0, 0.05)
        n = 0 if r > 0.9 else 1
        sd = rng.uniform(0.01, 0.5)
        poles = [dict(f_hz=f, zeta=z, f_sd=sd, cov_fz=[[sd * sd, 1e-6], [1e-6, 1e-5]])] * n
        f_rot = f / 2 if step % 3 else math.nan
        assert a.assign([dict(p) for p in poles], f_rot) == b.assign([dict(p) for p in poles], f_rot)
        assert [(t.id, t.x, t.c, t.harmonic, t.missed) for t in a.tracks] == \
               [(t.id, t.x, t.c, t.harmonic, t.missed) for t in b.tracks]
    assert a.next_id > 10
