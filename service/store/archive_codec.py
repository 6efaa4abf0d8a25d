"""Lossless codec of a window's float32 sample block (the transient archive, issue #16).

``encode(samples) -> bytes`` and ``decode(data, channels, n, codec) -> float32 (channels, n)``; the
block reads back bit-identical, NaN payloads, infinities and signed zeros included, because the
codec never does float arithmetic: it works on the 32-bit patterns.

Codec ``f4-delta-shuffle-zlib1`` (:data:`CODEC`), per channel:

1. the float32 bit patterns as uint32, each replaced by its difference to the previous one
   (modulo 2**32, so always invertible by a cumulative sum): neighbouring samples of a smooth
   signal share sign, exponent and the high mantissa bits, so the differences are small numbers;
2. byte shuffle: the n lowest bytes, then the n second bytes, ... (the high bytes, mostly 0x00
   or 0xff after the delta, end up together);
3. zlib (the standard library) at level 1.

Why this one (bench/archive.py and docs/archive.md measure it): on simulated FE-rotor startups
(x, y [m] with probe noise, keyphasor angle) it stores 0.59 of raw float32 against 0.71 for zlib
alone and 0.64 for shuffle + zlib, at ~0.25 ms per 3 x 2048-sample window; zlib level 6 gains
3 % more for 1.7x the CPU, lzma 4 % for 15x. The noise in the low mantissa bits is
incompressible, so no codec gets far below; blosc2/zstd were measured too (docs/archive.md) and
are not clearly better, so no new dependency.
"""
from __future__ import annotations

import zlib

import numpy as np

__all__ = ["CODEC", "CODECS", "CodecError", "encode", "decode"]

CODEC = "f4-delta-shuffle-zlib1"
CODECS = (CODEC,)  # what decode reads; a new codec gets a new name, old rows stay readable
LEVEL = 1


class CodecError(ValueError):
    """A stored block that cannot be decoded; the message names the problem."""


def encode(samples: np.ndarray) -> bytes:
    """Compressed bytes of a (channels, n) block, stored as float32 little-endian (the wire's
    type; float64 input is cast, so the caller should pass what the edge sent)."""
    a = np.asarray(samples)
    if a.ndim != 2:
        raise ValueError(f"samples must be (channels, n), got shape {a.shape}")
    u = np.ascontiguousarray(a, dtype="<f4").view("<u4")
    d = np.empty_like(u)
    d[:, :1] = u[:, :1]
    np.subtract(u[:, 1:], u[:, :-1], out=d[:, 1:])  # uint32 arithmetic wraps: invertible
    shuffled = d.view(np.uint8).reshape(u.shape[0], u.shape[1], 4).transpose(0, 2, 1)
    return zlib.compress(np.ascontiguousarray(shuffled).tobytes(), LEVEL)


def decode(data: bytes, channels: int, n: int, codec: str = CODEC) -> np.ndarray:
    """The float32 (channels, n) block that :func:`encode` compressed; :class:`CodecError` when the
    codec is unknown or the bytes do not hold ``channels`` x ``n`` samples."""
    if codec not in CODECS:
        raise CodecError(f"unknown sample codec {codec!r} (this build reads {', '.join(CODECS)})")
    try:
        raw = zlib.decompress(data)
    except zlib.error as exc:
        raise CodecError(f"corrupt sample block: {exc}") from None
    if len(raw) != 4 * channels * n:
        raise CodecError(f"sample block holds {len(raw)} bytes, expected {4 * channels * n} "
                         f"({channels} channels x {n} samples x 4)")
    shuffled = np.frombuffer(raw, np.uint8).reshape(channels, 4, n)
    d = np.ascontiguousarray(shuffled.transpose(0, 2, 1)).view("<u4").reshape(channels, n)
    u = np.cumsum(d, axis=1, dtype=np.uint32)  # wraps modulo 2**32 like the encoder's differences
    return u.view("<f4")
