"""The pure edge pipeline on a synthetic startup: windows, speed, state, angle and quality."""
import numpy as np

from edge.capture import CaptureConfig
from edge.pipeline import CHANNELS, Frontend
from edge.sources.base import ArraySource
from schemas.wire import Quality, WindowHeader
from schemas.wire import TransientState as S

FS = 1024.0


def startup(seconds=40.0, rpm1=3000.0, rest=3.0, seed=0):
    """Rest, then a linear startup; x, y the 1X response of a unit unbalance; 0/1 keyphasor."""
    t = np.arange(int(seconds * FS)) / FS
    rpm = np.clip((t - rest) / (seconds - rest), 0, 1) * rpm1
    phi = np.concatenate(([0.0], np.cumsum(rpm[:-1] * 2 * np.pi / 60) / FS))
    turns = np.floor(phi / (2 * np.pi))
    key = np.concatenate(([0.0], (np.diff(turns) > 0).astype(float)))
    rng = np.random.default_rng(seed)
    x = 1e-3 + 20e-6 * np.cos(phi) + 1e-7 * rng.standard_normal(len(t))
    y = 1e-3 + 20e-6 * np.sin(phi) + 1e-7 * rng.standard_normal(len(t))
    return t, rpm, phi, x, y, key


def run(src, **kw):
    fe = Frontend(src.fs, machine="m1", start_ns=10**18, **kw)
    out = []
    for c in src.chunks():
        out += fe.feed(c)
    return out + fe.flush()


def test_startup_windows():
    t, rpm, phi, x, y, key = startup()
    drafts = run(ArraySource(FS, x, y, key, chunk=300), size=512, hop=512)
    assert [d.start for d in drafts] == list(range(0, len(t) - 511, 512))
    assert drafts[0].state == S.stopped and Quality.no_keyphasor in drafts[0].quality
    late = [d for d in drafts if d.start / FS > 8]
    assert all(d.state == S.startup and d.quality == [] for d in late)
    assert len({d.run_id for d in late}) == 1 and late[0].run_id.startswith("m1:startup:")
    for d in late:
        sl = slice(d.start, d.start + 512)
        assert abs(d.speed_rpm - rpm[sl].mean()) < 0.01 * rpm[sl].mean() + 5
        err = np.angle(np.exp(1j * (d.samples[2] - np.mod(phi[sl], 2 * np.pi))))
        assert np.max(np.abs(err)) < 2 * 2 * np.pi * rpm[sl].max() / 60 / FS
        np.testing.assert_array_equal(d.samples[0], x[sl])
        assert d.t0_ns == 10**18 + round(d.start / FS * 1e9)
    h = WindowHeader(**late[0].header_fields("s", "m1", "p", 7))
    assert h.channels == CHANNELS and h.units == ["m", "m", "rad"] and h.ok


def test_seed_analysis_range():
    *_, x, y, key = startup()
    drafts = run(ArraySource(FS, x, y, key), capture=CaptureConfig(range_start_s=10.0, states=frozenset({S.startup})))
    kept = [d for d in drafts if d.keep]
    assert kept and all(d.state == S.startup for d in kept)
    start = 3.0 + 60 / (3000 / 37)  # where the speed passes stop_rpm (60 rpm)
    assert min(d.start / FS for d in kept) >= start + 10.0 - 1.0


def test_pulseless_and_nan_inputs_are_flagged():
    *_, x, y, key = startup(10.0, rest=0.0)
    x = x.copy()
    x[5000] = np.nan
    drafts = run(ArraySource(FS, x, y, np.zeros_like(key)))
    assert drafts and all(Quality.no_keyphasor in d.quality and d.speed_rpm == 0 for d in drafts)
    assert any(Quality.nan in d.quality for d in drafts)
