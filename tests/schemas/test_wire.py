"""Window frames: round trip, and every malformed frame named by WireError."""
from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from schemas.wire import MAGIC, Quality, TransientState, WindowHeader, WireError, decode_window, encode_window


def _header(**kw) -> WindowHeader:
    base = dict(site="s", machine="m", point="p", seq=7, t0_ns=1_700_000_000_123_456_789, fs=512.0, n=4,
                channels=["x", "y"], units=["m", "m"], speed_rpm=3000.0, state=TransientState.startup,
                quality=[Quality.clipping])
    base.update(kw)
    return WindowHeader(**base)


def test_round_trip_keeps_header_and_samples_exactly():
    h = _header()
    x = np.arange(8, dtype=np.float32).reshape(2, 4) * np.float32(1e-6)
    h2, x2 = decode_window(encode_window(h, x))
    assert h2 == h
    assert x2.dtype == np.dtype("<f4")
    np.testing.assert_array_equal(x2, x)
    assert not h2.ok  # clipping makes the window not-OK


def test_layout_is_magic_length_json_float32():
    h = _header(quality=[])
    x = np.ones((2, 4))
    b = encode_window(h, x)
    assert b[:4] == MAGIC
    (hlen,) = struct.unpack_from("<I", b, 4)
    assert len(b) == 8 + hlen + 2 * 4 * 4
    assert np.frombuffer(b[8 + hlen :], "<f4").tolist() == [1.0] * 8


@settings(max_examples=50, deadline=None)
@given(
    n=st.integers(1, 64),
    c=st.integers(1, 4),
    seq=st.integers(0, 2**53),
    data=st.data(),
)
def test_round_trip_property(n, c, seq, data):
    vals = data.draw(st.lists(st.floats(width=32, allow_nan=False), min_size=n * c, max_size=n * c))
    h = _header(n=n, seq=seq, channels=[f"c{i}" for i in range(c)], units=["m"] * c)
    x = np.array(vals, dtype=np.float32).reshape(c, n)
    h2, x2 = decode_window(encode_window(h, x))
    assert h2.seq == seq and h2.n == n
    np.testing.assert_array_equal(x2, x)


@pytest.mark.parametrize(
    "frame, words",
    [
        (b"", "shorter"),
        (b"XXXX\x00\x00\x00\x00", "magic"),
        (MAGIC + struct.pack("<I", 1000) + b"{}", "header length"),
        (MAGIC + struct.pack("<I", 2) + b"{]", "bad header"),
        (MAGIC + struct.pack("<I", 2) + b"{}", "bad header"),
    ],
)
def test_malformed_frames_are_named(frame, words):
    with pytest.raises(WireError, match=words):
        decode_window(frame)


def test_truncated_samples_and_wrong_version_are_named():
    good = encode_window(_header(), np.zeros((2, 4)))
    with pytest.raises(WireError, match="sample block"):
        decode_window(good[:-1])
    bad = good.replace(b'"version":1', b'"version":9')
    with pytest.raises(WireError, match="unsupported wire version"):
        decode_window(bad)


def test_header_rejects_inconsistent_channels():
    with pytest.raises(ValueError, match="units"):
        _header(units=["m"])
    with pytest.raises(ValueError, match="duplicate"):
        _header(channels=["x", "x"])
    with pytest.raises(WireError, match="shape"):
        encode_window(_header(), np.zeros((3, 4)))
