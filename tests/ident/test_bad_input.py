"""Bad input: a clear error or a window flagged not-OK, never a crash or garbage."""
import numpy as np
import pytest

from service.ident import Failure, IdentConfig, identify_window
from service.ident.angle import keyphasor_angle, rising_edges, window_flags
from service.ident.io import RecordError, read_record, record_fs, to_metres

from .simdata import ar2, rotor_record

FS = 512.0


def test_bad_channels_do_not_affect_others():
    rng = np.random.default_rng(0)
    y = ar2(rng, (6, 512))
    y[1, 3] = np.nan
    y[2, 300] = -np.inf
    y[3] = 2e-5
    y[4] = np.linspace(0, 1, 512) * 0  # zeros
    est, st = identify_window(y, FS)
    assert [e.ok for e in est] == [True, False, False, False, False, True]
    ref, _ = identify_window(y[[0, 5]], FS)
    assert est[0].poles[0].f_hz == pytest.approx(ref[0].poles[0].f_hz, rel=1e-12)
    assert est[5].poles[0].f_hz == pytest.approx(ref[1].poles[0].f_hz, rel=1e-12)
    for e in est[1:5]:
        assert e.reason and e.poles == []
    # the bad windows did not poison the state: next window all fine
    est2, _ = identify_window(ar2(rng, (6, 512)), FS, state=st)
    assert all(e.ok for e in est2)


@pytest.mark.parametrize("n", [0, 1, 2, 3, 5])
def test_window_too_short(n):
    est, st = identify_window(np.ones((2, n)) * np.arange(n), FS, config=IdentConfig(order=2))
    assert not any(e.ok for e in est)
    assert all(e.reason for e in est)


def test_short_windows_accumulate():
    y = ar2(np.random.default_rng(1), (1, 600))
    st = None
    for s in range(0, 600, 3):   # windows of 3 samples, shorter than order + parameters
        est, st = identify_window(y[:, s:s + 3], FS, state=st)
    assert est[0].ok and len(est[0].poles) == 1


def test_high_order_on_short_window():
    est, _ = identify_window(ar2(np.random.default_rng(2), (1, 40)), FS, config=IdentConfig(order=30))
    assert not est[0].ok and "too few" in est[0].reason and est[0].failure is Failure.too_few_samples


def test_argument_errors():
    with pytest.raises(ValueError):
        identify_window(np.zeros((2, 3, 4)), FS)
    with pytest.raises(ValueError):
        identify_window(np.zeros((2, 10)), 0.0)
    with pytest.raises(ValueError):
        identify_window(np.zeros((2, 10)), FS, angle=np.zeros(9))
    with pytest.raises(ValueError):
        identify_window(np.zeros((2, 10)), FS, state="not a state")
    with pytest.raises(ValueError):
        IdentConfig(order="high")
    with pytest.raises(ValueError):
        IdentConfig(forgetting=1.5)


def test_state_of_other_channel_set_restarts():
    rng = np.random.default_rng(3)
    _, st = identify_window(ar2(rng, (2, 512)), FS)
    est, st2 = identify_window(ar2(rng, (3, 512)), FS, state=st)
    assert len(est) == 3 and all(e.ok for e in est) and st2 is not st


def test_nan_angle_rows_are_skipped():
    rec = rotor_record(np.random.default_rng(4), 4096)
    kp = keyphasor_angle(rec["key"], FS)
    ang = kp.angle.copy()
    ang[:100] = np.nan
    est, _ = identify_window(rec["x"][None], FS, angle=ang, config=IdentConfig(harmonics=1))
    assert est[0].ok and abs(est[0].poles[0].f_hz - 44) < 1.5


def test_harmonics_without_angle_fall_back_to_plain_ar():
    """Harmonics configured but no angle (or a stopped shaft, angle 0): the never-excited harmonic
    columns drop out and the window is a plain AR estimate, identical to one without harmonics."""
    y = ar2(np.random.default_rng(5), (2, 512))
    plain, _ = identify_window(y, FS, config=IdentConfig(harmonics=0))
    for ang in (None, np.zeros(512)):
        est, st = identify_window(y, FS, angle=ang, config=IdentConfig(harmonics=2))
        assert all(e.ok for e in est)
        for a, b in zip(est, plain):
            assert a.poles[0].f_hz == pytest.approx(b.poles[0].f_hz, rel=1e-10)
            assert a.poles[0].f_sd == pytest.approx(b.poles[0].f_sd, rel=1e-10)
            assert np.all(a.theta[3:] == 0)
    assert est[0].speed_rpm == 0.0


def test_collinear_regressors_flagged():
    """A window whose lags are exactly collinear with the intercept (a pure ramp) is singular."""
    from service.ident import rls, solve

    st = rls.new_state(1, 2, 1, 1.0)
    rls.update(st, np.arange(100.0)[None], np.ones((100, 1)))
    sol = solve.solve(st)
    assert not sol.ok[0] and "singular" in sol.reason[0] and sol.failure[0] is Failure.singular


def test_non_uniform_time(tmp_path):
    t = np.arange(100) / FS
    t[50:] += 0.01
    with pytest.raises(RecordError, match="not uniform"):
        record_fs(t)
    with pytest.raises(RecordError, match="increasing"):
        record_fs(t[::-1])
    with pytest.raises(RecordError, match="nan"):
        record_fs(np.r_[t[:5], np.nan])


def test_bad_files(tmp_path):
    with pytest.raises(RecordError, match="no such file"):
        read_record(tmp_path / "missing.csv")
    p = tmp_path / "r.csv"
    p.write_text("t,x\n0,1\n1,2,3\n")
    with pytest.raises(RecordError, match="fields"):
        read_record(p)
    p.write_text("t,x\n0,abc\n")
    with pytest.raises(RecordError, match="non-numeric"):
        read_record(p)
    p.write_text("")
    with pytest.raises(RecordError, match="empty"):
        read_record(p)
    q = tmp_path / "r.wav"
    q.write_bytes(b"RIFF")
    with pytest.raises(RecordError, match="unknown format"):
        read_record(q)
    z = tmp_path / "r.npz"
    z.write_bytes(b"not a zip")
    with pytest.raises(RecordError, match="cannot read"):
        read_record(z)
    with pytest.raises(RecordError, match="unit"):
        to_metres(np.ones(3), "furlong")
    assert to_metres(np.ones(1), "um")[0] == pytest.approx(1e-6)


def test_missing_and_extra_pulses_flagged():
    rec = rotor_record(np.random.default_rng(6), 4096, rpm=1500.0)
    key = rec["key"].copy()
    edges = rising_edges(key)
    i = int(np.ceil(edges[30]))
    key[i - 1:i + 3] = key.min()                 # remove one pulse
    j = int(edges[60]) + 9
    key[j:j + 2] = key.max()                     # add a spurious one between two turns
    kp = keyphasor_angle(key, FS)
    assert kp.missing == 1 and kp.extra == 1
    assert set(kp.flags) == {"missing_pulse", "extra_pulse"}
    # the angle is still right: the filled-in turn and the dropped edge leave no phase error
    err = np.angle(np.exp(1j * (kp.angle - rec["angle"])))
    ok = np.isfinite(err)
    assert np.abs(err[ok]).max() < 0.2
    w30 = int(edges[30]) // 512
    assert "missing_pulse" in window_flags(kp, w30 * 512, (w30 + 1) * 512)
    assert window_flags(kp, 7 * 512, 8 * 512) == []


def test_no_pulses():
    kp = keyphasor_angle(np.zeros(1000), FS)
    assert kp.flags == ["no_keyphasor"] and np.isnan(kp.angle).all()
    kp = keyphasor_angle(np.r_[np.zeros(500), np.ones(500)], FS)   # one edge only
    assert kp.flags == ["no_keyphasor"]
    kp = keyphasor_angle(np.full(100, np.nan), FS)
    assert kp.flags == ["no_keyphasor"]


def test_keyphasor_any_amplitude_and_offset():
    rec = rotor_record(np.random.default_rng(7), 4096, rpm=3000.0, pulse_width=1.5)  # >1 sample wide
    for scale, off in ((1.0, 0.0), (-0.001, 24.0), (1e4, -5e3)):
        kp = keyphasor_angle(rec["key"] * abs(scale) + off, FS)
        assert kp.flags == []
        assert np.nanmedian(kp.speed_rpm) == pytest.approx(3000.0, rel=1e-3)


def test_overflowing_samples_reset_the_channel_and_recover():
    rng = np.random.default_rng(8)
    y = ar2(rng, (2, 512))
    y[0] *= 1e200           # finite, but its squares overflow
    est, st = identify_window(y, FS)
    assert not est[0].ok and "overflow" in est[0].reason and est[0].failure is Failure.overflow
    assert est[1].ok
    est, st = identify_window(ar2(rng, (2, 512)), FS, state=st)
    assert all(e.ok for e in est)
