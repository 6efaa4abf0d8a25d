"""Order selection (AIC, MDL, AICc), the stabilisation check, mode tracking, harmonic flag."""
import numpy as np
import pytest
from scipy.signal import lfilter

from service.ident import IdentConfig, identify_window, rls
from service.ident.order import criterion_values, information_criterion, select_order, stable_poles
from service.ident.poles import fzeta_to_z
from service.ident.tracking import ModeTracker, harmonic_order

FS = 512.0
MODES = [(44.0, 0.05), (120.0, 0.02)]


def ar4(rng, shape, noise=0.0):
    zs = [fzeta_to_z(f, z, FS) for f, z in MODES]
    a = np.real(np.poly([zs[0], np.conj(zs[0]), zs[1], np.conj(zs[1])]))
    shape = tuple(np.atleast_1d(shape))
    e = rng.standard_normal(shape[:-1] + (shape[-1] + 1000,))
    y = lfilter([1.0], a, e, axis=-1)[..., 1000:]
    return (y + noise * y.std() * rng.standard_normal(y.shape)) * 1e-6


def test_mdl_picks_true_order():
    y = ar4(np.random.default_rng(0), (50, 4096))
    st = rls.new_state(50, 12, 1, 1.0)
    rls.update(st, y, np.ones((4096, 1)))
    mdl, _ = select_order(st, "mdl")
    aic, _ = select_order(st, "aic")
    aicc, _ = select_order(st, "aicc")
    assert np.mean(mdl == 4) >= 0.9
    assert np.all(aic >= 4) and np.mean(aic >= mdl) == 1.0   # AIC under-penalises
    assert np.all(aicc <= aic)
    crit = criterion_values(st, "mdl")
    assert crit.shape == (50, 12) and np.isfinite(crit).all()


def test_information_criterion_formulas():
    ssr, n, k = 2.0, 100.0, 3
    base = n * np.log(ssr / n)
    assert information_criterion(ssr, n, k, "aic") == pytest.approx(base + 6)
    assert information_criterion(ssr, n, k, "mdl") == pytest.approx(base + 3 * np.log(100))
    assert information_criterion(ssr, n, k, "aicc") == pytest.approx(base + 6 + 24 / 96)


def test_auto_order_reports_both_modes_stable():
    y = ar4(np.random.default_rng(1), (3, 4096))
    est, _ = identify_window(y, FS, config=IdentConfig(order="auto", max_order=12))
    for e in est:
        assert e.ok and e.order >= 4
        stable = [p for p, s in zip(e.poles, e.stable) if s]
        for f0, z0 in MODES:
            # within 4 of the estimator's own sd (seeds 1-5: normalised errors look N(0, 1), max 2.5)
            assert any(abs(p.f_hz - f0) < 4 * p.f_sd and abs(p.zeta - z0) < 4 * p.zeta_sd for p in stable)


def test_stabilisation_check():
    zs = fzeta_to_z(np.array([44.0, 120.0]), np.array([0.05, 0.02]), FS)
    seq = [np.array([zs[0]]), np.array([zs[0] * 1.0001, zs[1]]), np.array([zs[0], zs[1] * 0.99999, 0.3j])]
    st = stable_poles(seq, FS, need=1)
    assert list(st[0]) == [False]
    assert list(st[1]) == [True, False]        # 120 Hz new at order 2
    assert list(st[2]) == [True, True, False]  # spurious pole not stable


def test_mode_ids_stable_across_windows():
    rng = np.random.default_rng(2)
    y = ar4(rng, (2, 512 * 12))
    cfg = IdentConfig(order=4)
    st = None
    ids = {44.0: set(), 120.0: set()}
    for w in range(12):
        est, st = identify_window(y[:, w * 512:(w + 1) * 512], FS, config=cfg, state=st, restart=True)
        for p in est[0].poles:
            for f0 in ids:
                if abs(p.f_hz - f0) < 6:
                    ids[f0].add(p.mode)
    assert len(ids[44.0]) == 1 and len(ids[120.0]) == 1 and ids[44.0] != ids[120.0]


def test_tracker_assignment_is_order_independent():
    tr = ModeTracker()
    cov = np.diag([0.25, 1e-4])
    a = dict(f_hz=44.0, zeta=0.05, f_sd=0.5, cov_fz=cov)
    b = dict(f_hz=120.0, zeta=0.02, f_sd=0.5, cov_fz=cov)
    ids1, _ = tr.assign([a, b])
    ids2, _ = tr.assign([dict(b, f_hz=120.4), dict(a, f_hz=43.7)])
    assert ids2 == [ids1[1], ids1[0]]
    ids3, _ = tr.assign([dict(a, f_hz=80.0)])   # far from both: a new mode
    assert ids3[0] not in ids1


def test_harmonic_flag_locked_to_speed():
    """A strong 1X line seen by plain AR is a pole at running speed: flagged harmonic 1 once it
    stays there (second window on), while the structural mode is not flagged."""
    rng = np.random.default_rng(3)
    n = 512 * 6
    rpm = np.linspace(1500, 1560, n)
    ang = 2 * np.pi * np.cumsum(rpm / 60) / FS
    y = ar4(rng, n)[None] + 1e-4 * np.cos(ang)   # 1X about 17x the response rms
    cfg = IdentConfig(order=4)
    st = None
    flags = []
    for w in range(6):
        s = slice(w * 512, (w + 1) * 512)
        est, st = identify_window(y[:, s], FS, angle=ang[s], config=cfg, state=st, restart=True)
        f_rot = est[0].speed_rpm / 60
        near = [p for p in est[0].poles if abs(p.f_hz - f_rot) < 0.5]
        assert near, [p.f_hz for p in est[0].poles]
        flags.append(near[0].harmonic)
        assert all(p.harmonic == 0 for p in est[0].poles if abs(p.f_hz - 44) < 3)
    assert flags[1:] == [1] * 5


def test_harmonic_order():
    assert harmonic_order(50.2, 0.1, 25.0) == 2
    assert harmonic_order(44.0, 0.5, 25.0) == 0
    assert harmonic_order(25.0, 0.1, float("nan")) == 0


def test_measurement_noise_bias_and_over_ordering():
    """20 dB of white measurement noise biases the AR(2) damping upward (0.05 -> ~0.13, design.md
    section 2); order="auto" over-orders, and its stable pole has the true damping back."""
    from .simdata import ar2

    rng = np.random.default_rng(0)
    y = ar2(rng, (4, 8192))
    y = y + 0.1 * y.std() * rng.standard_normal(y.shape)
    ar2_est, _ = identify_window(y, FS, config=IdentConfig(order=2))
    auto, _ = identify_window(y, FS, config=IdentConfig(order="auto", max_order=16))
    for a, b in zip(ar2_est, auto):
        assert a.poles[0].zeta > 0.1
        assert b.order > 2
        [p] = [p for p, s in zip(b.poles, b.stable) if s]
        assert abs(p.f_hz - 44.0) < 0.6 and abs(p.zeta - 0.05) < 0.01


def test_forward_and_backward_whirl_keep_their_ids():
    """Complex x + jy with a forward and a backward mode at the same |f|: tracked apart."""
    rng = np.random.default_rng(9)
    zf = complex(fzeta_to_z(44.0, 0.05, FS))
    a = np.poly([zf, np.conj(zf) * 0.999])
    e = (rng.standard_normal(512 * 8 + 500) + 1j * rng.standard_normal(512 * 8 + 500)) / np.sqrt(2)
    y = lfilter([1.0], a, e)[500:] * 1e-6
    st = None
    seen = {1: set(), -1: set()}
    for w in range(8):
        est, st = identify_window(y[None, w * 512:(w + 1) * 512], FS, state=st, restart=True)
        assert est[0].ok and len(est[0].poles) == 2
        for p in est[0].poles:
            seen[int(np.sign(p.im))].add(p.mode)
    assert len(seen[1]) == 1 and len(seen[-1]) == 1 and seen[1] != seen[-1]
