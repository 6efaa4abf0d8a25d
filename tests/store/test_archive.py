"""The transient archive's store side: the codec reads back bit-identical, rows are written in the
caller's transaction, and :func:`run_record` rebuilds a run (t, x, y, key, angle; gaps NaN), on
SQLite and PostgreSQL."""
from __future__ import annotations

import numpy as np
import pytest
from sqlalchemy import func, select

from schemas.wire import TransientState, WindowHeader
from service.store import models as m
from service.store.archive import ArchiveItem, run_record, save_samples, window_samples
from service.store.archive_codec import CODEC, CODECS, CodecError, decode, encode
from service.store.writes import save_windows
from tests.store.archive_helpers import T_START, edge_windows

FS, N = 512.0, 512


def bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype="<f4").view("<u4")


# -- codec ---------------------------------------------------------------------------------

@pytest.mark.parametrize("codec", CODECS)
def test_random_bit_patterns_read_back_identical_nan_payloads_and_infinities_included(codec):
    rng = np.random.default_rng(7)
    u = rng.integers(0, 2**32, size=(3, 4096), dtype=np.uint64).astype(np.uint32)
    # the special patterns at fixed places: quiet/signalling NaNs with payloads, +-inf, -0, subnormals, max
    special = np.array([0x7FC00000, 0x7FC0BEEF, 0xFFC00001, 0x7F800001, 0x7FBFFFFF, 0x7F800000, 0xFF800000,
                        0x80000000, 0x00000001, 0x807FFFFF, 0x7F7FFFFF, 0x00000000], dtype=np.uint32)
    u[1, :special.size] = special
    a = u.view("<f4")
    assert np.isnan(a).sum() > 5
    back = decode(encode(a, codec), 3, 4096, codec)
    assert back.dtype == np.dtype("<f4") and back.shape == (3, 4096)
    assert np.array_equal(bits(back), u)


@pytest.mark.parametrize("block", [
    np.zeros((2, 1), np.float32),
    np.full((1, 7), np.float32(-0.0)),
    np.full((3, 100), np.float32(np.nan)),
    np.linspace(-1, 1, 2 * 999, dtype=np.float32).reshape(2, 999),
])
@pytest.mark.parametrize("codec", CODECS)
def test_edge_cases_round_trip(block, codec):
    assert np.array_equal(bits(decode(encode(block, codec), *block.shape, codec)), bits(block))


@pytest.mark.parametrize("codec", CODECS)
def test_real_windows_round_trip_and_compress(codec):
    import zlib

    windows = edge_windows()
    raw = stored = plain = 0
    for _, s in windows:
        data = encode(s, codec)
        assert np.array_equal(bits(decode(data, *s.shape, codec)), bits(s))
        raw, stored, plain = raw + s.nbytes, stored + len(data), plain + len(zlib.compress(s.tobytes(), 6))
    # x, y with probe noise and the angle ramp: ~0.65 of raw float32 (delta + shuffle), zlib alone ~0.8
    assert stored / raw < 0.72 and stored < 0.9 * plain


def test_a_float64_block_is_stored_as_its_float32_values():
    x = np.array([[1 / 3, np.pi, 1e-7]])
    assert np.array_equal(decode(encode(x), 1, 3), x.astype(np.float32))


def test_bad_blocks_are_refused_naming_the_problem():
    block = np.random.default_rng(1).standard_normal((2, 64)).astype(np.float32)
    data = encode(block)
    with pytest.raises(CodecError, match="unknown sample codec 'lz9'"):
        decode(data, 2, 64, "lz9")
    with pytest.raises(CodecError, match="unknown sample codec 'lz9'"):
        encode(block, "lz9")
    with pytest.raises(CodecError, match="expected 768"):
        decode(data, 3, 64)
    for codec in CODECS:  # a flipped byte in the middle: an error (zstd's checksum), never other samples
        d = bytearray(encode(block, codec))
        d[len(d) // 2] ^= 0x55
        with pytest.raises(CodecError, match="corrupt"):
            decode(bytes(d), 2, 64, codec)


# -- rows ----------------------------------------------------------------------------------

def _header(seq: int, *, run_id: str | None = "m1:startup:0", state=TransientState.startup, point: str = "p1",
            t0_ns: int | None = None, fs: float = FS) -> WindowHeader:
    return WindowHeader(site="s1", machine="m1", point=point, seq=seq,
                        t0_ns=T_START + seq * round(N / fs * 1e9) if t0_ns is None else t0_ns, fs=fs, n=N,
                        channels=["x", "y", "angle"], units=["m", "m", "rad"], speed_rpm=1500.0, state=state,
                        run_id=run_id)


F_ROT = 25.3  # [Hz] shaft speed of the synthetic windows (no turn ends exactly on a sample)


def _samples(seq: int, seed: int = 0) -> np.ndarray:
    """x, y [m] and the keyphasor angle of a shaft turning at F_ROT, continuous over seqs."""
    i = seq * N + np.arange(N)
    phase = 2 * np.pi * F_ROT * i / FS
    rng = np.random.default_rng(seed + seq)
    x = 20e-6 * np.cos(phase - 0.3) + 1e-7 * rng.standard_normal(N)
    y = 20e-6 * np.sin(phase - 0.3) + 1e-7 * rng.standard_normal(N)
    return np.vstack([x, y, np.mod(phase, 2 * np.pi)]).astype("<f4")


def _store(Session, seqs, archive, **kw):
    items = [(_header(s, **kw), _samples(s)) for s in seqs]
    with Session() as s:
        save_windows(s, [(h, []) for h, _ in items])
        n = save_samples(s, [ArchiveItem(h, x) for h, x in items if h.seq in archive])
        s.commit()
    return items, n


def test_samples_are_written_in_the_callers_transaction_and_read_back_identical(Session):
    items, n = _store(Session, range(4), archive={0, 1, 2, 3})
    assert n == 4
    with Session() as s:
        wid = {w.seq: w.id for w in s.scalars(select(m.Window))}
        for h, x in items:
            b = window_samples(s, wid[h.seq])
            assert np.array_equal(bits(b.samples), bits(x))
            assert (b.t0_ns, b.fs, b.channels, b.units, b.kind) == (h.t0_ns, FS, ["x", "y", "angle"],
                                                                      ["m", "m", "rad"], "transient")
        row = s.scalars(select(m.WindowSamples)).first()
        assert row.codec == CODEC and row.raw_bytes == 3 * N * 4 and row.run_id is not None
        # again (a replay): nothing new; a window never stored: nothing
        assert save_samples(s, [ArchiveItem(h, x) for h, x in items]) == 0
        assert save_samples(s, [ArchiveItem(_header(99), _samples(99))]) == 0
        s.commit()
        assert s.scalar(select(func.count()).select_from(m.WindowSamples)) == 4


def test_a_rolled_back_transaction_leaves_no_samples(Session):
    with Session() as s:
        h = _header(0)
        save_windows(s, [(h, [])])
        assert save_samples(s, [ArchiveItem(h, _samples(0))]) == 1
        s.rollback()
    with Session() as s:
        assert s.scalar(select(func.count()).select_from(m.WindowSamples)) == 0


def test_a_block_that_does_not_match_its_header_is_refused(Session):
    with Session() as s:
        h = _header(0)
        save_windows(s, [(h, [])])
        with pytest.raises(ValueError, match=r"shape \(2, 512\)"):
            save_samples(s, [ArchiveItem(h, _samples(0)[:2])])


def test_a_window_without_samples_is_a_lookup_error(Session):
    with Session() as s, pytest.raises(LookupError, match="window 12345 has no archived samples"):
        window_samples(s, 12345)


# -- run_record ----------------------------------------------------------------------------

def _run_id(Session) -> int:
    with Session() as s:
        return s.scalar(select(m.Run.id))


def test_run_record_rebuilds_the_run_with_gaps_as_nan(Session):
    items, _ = _store(Session, range(6), archive={0, 1, 3, 4, 5})  # window 2 stored, not archived
    rid = _run_id(Session)
    with Session() as s:
        rec = run_record(s, rid)
    L = 6 * N
    assert rec.point == "p1" and rec.fs == FS and rec.t0_ns == T_START and len(rec.window_ids) == 5
    assert all(a.dtype == np.float64 and a.shape == (L,) for a in rec.columns().values())
    assert np.allclose(rec.t, np.arange(L) / FS, rtol=0, atol=1e-12)
    gap = slice(2 * N, 3 * N)
    assert np.isnan(rec.x[gap]).all() and np.isnan(rec.y[gap]).all() and np.isnan(rec.angle[gap]).all()
    assert (rec.key[gap] == 0).all()
    ok = np.ones(L, bool)
    ok[gap] = False
    sent = np.hstack([x for _, x in items]).astype(float)
    assert np.array_equal(rec.x[ok], sent[0][ok]) and np.array_equal(rec.y[ok], sent[1][ok])
    # key: one pulse per turn, on the sample where the angle wraps (known answer from F_ROT)
    turns = np.floor(F_ROT * np.arange(L) / FS)
    expected = np.flatnonzero(np.diff(turns) > 0) + 1
    expected = expected[ok[expected] & ok[expected - 1]]
    assert np.array_equal(np.flatnonzero(rec.key), expected)
    # angle unwrapped: a straight line at 2 pi F_ROT inside each stretch between gaps
    before = np.flatnonzero(ok[: 2 * N])
    slope = np.polyfit(rec.t[before], rec.angle[before], 1)[0]
    assert slope == pytest.approx(2 * np.pi * F_ROT, rel=1e-6)


def test_run_record_is_what_the_diagnosis_accepts(Session):
    from service.diagnosis.checks import check_amplitude, check_time, gap_mask

    _store(Session, range(4), archive={0, 2, 3})
    with Session() as s:
        rec = run_record(s, _run_id(Session))
    assert check_time(rec.t) == pytest.approx(FS)
    ok = ~gap_mask(rec.x, rec.y)
    assert ok.sum() == 3 * N
    check_amplitude(rec.x[ok], rec.y[ok], "m")


def test_run_record_picks_a_point_and_names_what_is_missing(Session):
    _store(Session, range(3), archive={0, 1, 2})
    _store(Session, range(2), archive={0, 1}, point="p2")
    rid = _run_id(Session)
    with Session() as s:
        assert run_record(s, rid).point == "p1"  # the most archived windows
        rec2 = run_record(s, rid, point="p2")
        assert rec2.point == "p2" and rec2.x.size == 2 * N
        with pytest.raises(LookupError, match="run .* no archived samples of point 'p9' .*p1, p2"):
            run_record(s, rid, point="p9")
        with pytest.raises(LookupError, match="run 424242 has no archived samples"):
            run_record(s, 424242)


def test_run_record_refuses_mixed_sampling_rates(Session):
    with Session() as s:
        hs = [_header(0), _header(1, fs=1024.0, t0_ns=T_START + 10**9)]
        save_windows(s, [(h, []) for h in hs])
        save_samples(s, [ArchiveItem(h, _samples(h.seq)) for h in hs])
        s.commit()
    with Session() as s, pytest.raises(ValueError, match="different sampling rates"):
        run_record(s, _run_id(Session))


def test_run_record_of_a_simulated_edge_run(Session):
    windows = edge_windows()
    with Session() as s:
        save_windows(s, [(h, []) for h, _ in windows])
        save_samples(s, [ArchiveItem(h, x) for h, x in windows])
        s.commit()
    with Session() as s:
        rec = run_record(s, _run_id(Session))
    sent = np.hstack([x for _, x in windows])
    assert np.array_equal(rec.x, sent[0].astype(float)) and not np.isnan(rec.x).any()
    # the edge's keyphasor: the angle's wraps are the pulses; count matches the turns of the run
    turns = (rec.angle[-1] - rec.angle[0]) / (2 * np.pi)
    assert abs(rec.key.sum() - turns) <= 1.5
