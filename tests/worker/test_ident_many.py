"""identify_many (stacked solve across points) against identify_window window by window."""
from __future__ import annotations

import numpy as np
import pytest

from service.ident import IdentConfig, identify_window
from service.ident.many import identify_many, stackable

FS, N = 512.0, 512


def ar2(rng, zeta: float, f: float, n: int = N) -> np.ndarray:
    r, th = np.exp(-zeta * 2 * np.pi * f / FS), 2 * np.pi * f * np.sqrt(1 - zeta**2) / FS
    e = rng.standard_normal((2, n + 200)) * 1e-6
    y = np.zeros_like(e)
    for t in range(2, n + 200):
        y[:, t] = 2 * r * np.cos(th) * y[:, t - 1] - r * r * y[:, t - 2] + e[:, t]
    return y[:, 200:]


def points(seed: int = 0):
    """Per point a list of (y, angle) windows: different modes, speeds, and the bad cases."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(7):
        f = 30.0 + 7 * k
        ws = []
        for s in range(5):
            y = ar2(rng, 0.02 + 0.01 * (s % 3), f) + 0.3e-6 * np.cos(2 * np.pi * (20 + k) * np.arange(N) / FS)
            angle = np.mod(2 * np.pi * (20 + k) * np.arange(N) / FS, 2 * np.pi)
            if k == 1 and s == 2:
                y[0, 100] = np.nan                  # a non-finite channel
            if k == 2 and s == 3:
                y[1] = 1e-6                         # a flat channel
            if k == 3:
                angle = np.zeros(N)                 # shaft not turning: plain AR
            if k == 4 and s >= 1:
                angle[50:60] = np.nan               # unknown angle rows
            if k == 5:
                angle = None                        # no keyphasor at all
            ws.append((y, angle))
        out.append(ws)
    return out


def same(a, b) -> None:  # noqa: ANN001
    assert len(a) == len(b)
    for ea, eb in zip(a, b):
        assert (ea.ok, ea.reason, ea.order) == (eb.ok, eb.reason, eb.order)
        assert [(p.mode, p.harmonic) for p in ea.poles] == [(p.mode, p.harmonic) for p in eb.poles]
        for pa, pb in zip(ea.poles, eb.poles):
            np.testing.assert_allclose([pa.f_hz, pa.zeta, pa.re, pa.im, pa.f_sd, pa.zeta_sd],
                                       [pb.f_hz, pb.zeta, pb.re, pb.im, pb.f_sd, pb.zeta_sd], rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(pa.cov_fz, pb.cov_fz, rtol=1e-7, atol=1e-18)
        np.testing.assert_allclose(ea.sigma2, eb.sigma2, rtol=1e-9)
        assert ea.real_poles == pytest.approx(eb.real_poles, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("config", [IdentConfig(order=2, harmonics=2, forgetting=0.99),
                                    IdentConfig(order=4, harmonics=0, forgetting=1.0),
                                    IdentConfig(order=3, harmonics=1, forgetting=0.995, intercept=False, track=False)])
def test_stacked_windows_give_what_identify_window_gives_window_by_window(config):
    data = points()
    ref_states = [None] * len(data)
    many_states = [None] * len(data)
    bad = []
    for s in range(5):
        ref = []
        for k, ws in enumerate(data):
            y, angle = ws[s]
            est, ref_states[k] = identify_window(y, FS, angle=angle, config=config, state=ref_states[k])
            ref.append(est)
        got = identify_many([(ws[s][0], FS, ws[s][1], many_states[k]) for k, ws in enumerate(data)], config)
        for k, (est, st) in enumerate(got):
            many_states[k] = st
            same(est, ref[k])
        bad += [e.reason for est in ref for e in est if not e.ok]
    assert any(e.ok and e.poles for e in ref[0])
    assert any("non-finite" in r for r in bad) and any("flat" in r for r in bad)


def test_other_configurations_and_a_fresh_state_per_window_fall_through_unchanged():
    cfg = IdentConfig(order="auto", max_order=6)
    assert not stackable(cfg) and stackable(IdentConfig(order=2))
    data = points(1)
    got = identify_many([(ws[0][0], FS, ws[0][1], None) for ws in data], cfg)
    for (est, _), ws in zip(got, data):
        same(est, identify_window(ws[0][0], FS, angle=ws[0][1], config=cfg)[0])


def test_a_state_passed_twice_or_malformed_input_is_refused():
    y = np.random.default_rng(0).standard_normal((2, N))
    cfg = IdentConfig(order=2)
    _, st = identify_window(y, FS, config=cfg)
    with pytest.raises(ValueError, match="two windows"):
        identify_many([(y, FS, None, st), (y, FS, None, st)], cfg)
    with pytest.raises(ValueError, match="fs"):
        identify_many([(y, -1.0, None, None)], cfg)
    with pytest.raises(ValueError, match="angle"):
        identify_many([(y, FS, np.zeros(3), None)], cfg)
