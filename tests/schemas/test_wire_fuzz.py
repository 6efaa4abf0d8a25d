"""Fuzzing the window decoder: any bytes give a frame or a WireError, nothing else."""
from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from schemas.wire import WindowHeader, WireError, decode_window, encode_window

GOOD = encode_window(
    WindowHeader(site="s", machine="m", point="p", seq=1, t0_ns=1, fs=512.0, n=8, channels=["x", "y"],
                 units=["m", "m"], speed_rpm=100.0),
    np.zeros((2, 8)),
)


def _decode_or_wire_error(frame: bytes) -> None:
    try:
        header, samples = decode_window(frame)
    except WireError:
        return
    assert samples.shape == (len(header.channels), header.n)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600))
def test_arbitrary_bytes(frame):
    _decode_or_wire_error(frame)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.integers(0, len(GOOD) - 1), st.integers(0, 255)), min_size=1, max_size=8),
       st.integers(0, len(GOOD)))
def test_mutated_valid_frames(flips, cut):
    frame = bytearray(GOOD[:cut] if cut < len(GOOD) // 2 else GOOD)
    for pos, val in flips:
        if pos < len(frame):
            frame[pos] = val
    _decode_or_wire_error(bytes(frame))


@settings(max_examples=100, deadline=None)
@given(st.dictionaries(st.sampled_from(["seq", "fs", "n", "channels", "units", "state", "quality", "version", "t0_ns"]),
                       st.one_of(st.integers(-5, 5), st.floats(allow_nan=True), st.text(max_size=5),
                                 st.lists(st.text(max_size=3), max_size=3), st.none())))
def test_hostile_header_fields(fields):
    import json
    import struct

    head = json.loads(GOOD[8 : 8 + struct.unpack_from("<I", GOOD, 4)[0]])
    head.update(fields)
    raw = json.dumps(head).encode()
    frame = b"PWW1" + struct.pack("<I", len(raw)) + raw + b"\x00" * 64
    _decode_or_wire_error(frame)
