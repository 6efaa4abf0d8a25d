"""Each file format round-trips a known signal; units and channel mapping; the simulator source."""
import numpy as np
import pytest

from edge.sources.base import ArraySource, Chunk, from_metres, paced, to_metres
from edge.sources.replay import ChannelMap, ReplayError, ReplaySource, write_table
from edge.sources.sim import SimSource, run_chunks

FS = 1024.0


def known(n=3000):
    i = np.arange(n)
    x = 40e-6 * np.sin(2 * np.pi * 44.0 * i / FS) + 1e-3
    y = 35e-6 * np.cos(2 * np.pi * 44.0 * i / FS + 0.3) + 1.1e-3
    key = (np.mod(i, 41) == 0).astype(float)
    return x, y, key


def collect(src):
    cs = list(src.chunks())
    return tuple(np.concatenate([getattr(c, f) for c in cs]) for f in ("x", "y", "key"))


@pytest.mark.parametrize("fmt", ["csv", "npz", "parquet", "tdms"])
def test_lossless_formats_round_trip(tmp_path, fmt):
    x, y, key = known()
    path = write_table(tmp_path / f"run.{fmt}", {"x": x, "y": y, "key": key}, FS)
    src = ReplaySource(path, chunk=700)
    assert src.fs == pytest.approx(FS, rel=1e-9)
    gx, gy, gk = collect(src)
    np.testing.assert_array_equal(gx, x)
    np.testing.assert_array_equal(gy, y)
    np.testing.assert_array_equal(gk, key)


def test_wav_round_trips_within_its_resolution(tmp_path):
    x, y, key = known()
    um = {"0": from_metres(x - 1e-3, "um"), "1": from_metres(y - 1.1e-3, "um"), "2": key}
    mapping = ChannelMap(x="0", y="1", key="2", unit="um")
    for dtype, tol in [("float32", 1e-6 * 100 * 2**-23), ("int16", 1e-6 * 100 / 32768)]:
        path = write_table(tmp_path / f"run-{dtype}.wav", um, FS, wav_full_scale=100.0, wav_dtype=dtype)
        src = ReplaySource(path, mapping, wav_full_scale=100.0)
        assert src.fs == FS
        gx, gy, gk = collect(src)
        assert np.max(np.abs(gx - (x - 1e-3))) <= tol
        assert np.max(np.abs(gy - (y - 1.1e-3))) <= tol
        assert np.max(np.abs(gk - key)) <= 1e-2  # the 0/1 key is 1 % of full scale


def test_units_and_mapping(tmp_path):
    x, y, key = known(500)
    volts = {"t": np.arange(500) / FS, "kp": key, "h": -from_metres(x, "V", 7.87), "v": -from_metres(y, "V", 7.87)}
    path = write_table(tmp_path / "probe.csv", volts, FS)
    src = ReplaySource(path, ChannelMap.parse("x=h,y=v,key=kp", unit="V", sensitivity_v_per_mm=-7.87))
    gx, gy, _ = collect(src)
    np.testing.assert_allclose(gx, x, rtol=1e-12)
    np.testing.assert_allclose(gy, y, rtol=1e-12)
    assert src.fs == pytest.approx(FS)
    np.testing.assert_allclose(to_metres(np.array([1.0]), "mil"), [25.4e-6])
    np.testing.assert_allclose(to_metres(np.array([7.87]), "V"), [1e-3])
    with pytest.raises(ValueError, match="unit"):
        to_metres(np.ones(2), "inch")


def test_clear_errors(tmp_path):
    x, y, key = known(100)
    path = write_table(tmp_path / "a.npz", {"h": x, "v": y, "key": key}, FS)
    with pytest.raises(ReplayError, match="no column"):
        ReplaySource(path)
    with pytest.raises(ReplayError, match="does not exist"):
        ReplaySource(tmp_path / "missing.csv")
    bad = tmp_path / "bad.parquet"
    bad.write_bytes(b"not parquet")
    with pytest.raises(ReplayError, match="cannot read"):
        ReplaySource(bad)
    t_jitter = np.cumsum(np.r_[0, np.full(99, 1e-3)]) + np.r_[0, 0.0005, np.zeros(98)]
    jitter = write_table(tmp_path / "j.csv", {"t": t_jitter, "x": x, "y": y, "key": key}, FS)
    with pytest.raises(ReplayError, match="uniform"):
        ReplaySource(jitter)
    with pytest.raises(ReplayError, match="format"):
        ReplaySource(tmp_path / "a.xyz")


def test_paced_source_waits_for_sample_time():
    fake = {"now": 0.0}
    slept = []

    def sleep(d):
        slept.append(d)
        fake["now"] += d

    x, y, key = known(1024)
    src = ArraySource(FS, x, y, key, chunk=256)
    out = list(paced(src.chunks(), FS, rate=2.0, clock=lambda: fake["now"], sleep=sleep))
    assert len(out) == 4
    assert fake["now"] == pytest.approx(1024 / FS / 2.0)  # half real time at rate 2


def test_sim_source_protocol_and_default_model():
    x, y, key = known(1000)
    src = SimSource(FS, duration=None, chunk=300, fn=run_chunks(x, y, key))
    gx, _, _ = collect(src)
    np.testing.assert_array_equal(gx, x)
    sim = SimSource(512.0, duration=2.0, chunk=256, seed=1, run_seconds=2.0)  # whatever service.physics provides
    chunks = list(sim.chunks())
    assert sum(len(c) for c in chunks) == 1024 and all(isinstance(c, Chunk) for c in chunks)
    assert np.all(np.isfinite(np.concatenate([c.x for c in chunks])))
