"""Transient simulator: streaming equals one-shot, keyphasor counts turns, output contract."""
import numpy as np

from service.physics import RotorStream, SpeedProfile, simulate_run


def test_stream_in_chunks_equals_one_run():
    rec = simulate_run("seed-a", "startup", rpm_max=3100, duration=4.0, fs=512, force_noise=0.0)
    st = RotorStream("seed-a", SpeedProfile.named("startup", 3100, 4.0), 512, force_noise=0.0)
    parts = [st.next(m) for m in (100, 412, 512, 1024)]
    x = np.concatenate([p["x"] for p in parts])
    key = np.concatenate([p["key"] for p in parts])
    assert len(x) == len(rec.x) == 2048
    np.testing.assert_allclose(x, rec.x, rtol=0, atol=1e-12 * np.abs(rec.x).max())
    np.testing.assert_array_equal(key, rec.key)


def test_keyphasor_counts_shaft_turns():
    rec = simulate_run("seed-a", "startup", rpm_max=6000, duration=10.0, fs=512, force_noise=0.0)
    turns = 6000 / 60 * 10 / 2  # linear ramp: mean speed x duration
    # one pulse at t = 0 (angle 0) plus one per completed turn
    assert abs(rec.key.sum() - (np.floor(turns) + 1)) <= 1
    t, x, y, key, speed = rec
    assert np.all(np.diff(t) > 0) and speed[-1] > 5990 and set(np.unique(key)) <= {0.0, 1.0}
