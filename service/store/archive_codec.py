"""Lossless codec of a window's float32 sample block (the transient archive, issue #16).

``encode(samples) -> bytes`` and ``decode(data, channels, n, codec) -> float32 (channels, n)``; the
block reads back bit-identical, NaN payloads, infinities and signed zeros included, because the
codec never does float arithmetic: it works on the 32-bit patterns.

Codec ``f4-delta-shuffle-zstd3`` (:data:`CODEC`, the one written), per channel:

1. the float32 bit patterns as uint32, each replaced by its difference to the previous one
   (modulo 2**32, so always invertible by a cumulative sum): neighbouring samples of a smooth
   signal share sign, exponent and the high mantissa bits, so the differences are small numbers;
2. byte shuffle: the n lowest bytes, then the n second bytes, ... (the high bytes, mostly 0x00
   or 0xff after the delta, end up together);
3. Zstandard level 3 (``zstandard``, PyPI). ``f4-delta-shuffle-zlib1`` is the same with the
   standard library's zlib at level 1 instead; both are read, a row names its codec.

Why (bench/archive.py, docs/archive.md): on simulated FE-rotor startups through the edge pipeline
(x, y [m] with probe noise, the keyphasor angle; 3 x 512 samples at 512 Hz) steps 1-2 + zstd 3
store 0.64 of raw float32 in ~60 us a window; zlib 1 after the same steps 0.65 in ~170-250 us,
zlib alone 0.81, blosc2 (shuffle + zstd) 0.61-0.66 at more CPU or a worse ratio. The noise in the
low mantissa bits is incompressible, so no codec gets far below; zstd is the cheapest per window
on the worker's hot path at the best ratio, hence the dependency.
"""
from __future__ import annotations

import threading
import zlib

import numpy as np
import zstandard

__all__ = ["CODEC", "CODECS", "CodecError", "encode", "decode"]

ZSTD, ZLIB = "f4-delta-shuffle-zstd3", "f4-delta-shuffle-zlib1"
CODEC = ZSTD
CODECS = (ZSTD, ZLIB)  # what decode reads; a new codec gets a new name, old rows stay readable
_local = threading.local()  # zstandard (de)compressors must not be shared between threads


def _zstd_c() -> zstandard.ZstdCompressor:
    c = getattr(_local, "c", None)
    if c is None:
        # the content size in the frame (checked before decoding) and a checksum (a corrupt row is
        # an error, never silently different samples): 4 bytes more per window
        c = _local.c = zstandard.ZstdCompressor(level=3, write_checksum=True)
    return c


def _zstd_d() -> zstandard.ZstdDecompressor:
    d = getattr(_local, "d", None)
    if d is None:
        d = _local.d = zstandard.ZstdDecompressor()
    return d


def _shuffled(samples: np.ndarray) -> bytes:
    a = np.asarray(samples)
    if a.ndim != 2:
        raise ValueError(f"samples must be (channels, n), got shape {a.shape}")
    u = np.ascontiguousarray(a, dtype="<f4").view("<u4")
    d = np.empty_like(u)
    d[:, :1] = u[:, :1]
    np.subtract(u[:, 1:], u[:, :-1], out=d[:, 1:])  # uint32 arithmetic wraps: invertible
    return np.ascontiguousarray(d.view(np.uint8).reshape(u.shape[0], u.shape[1], 4).transpose(0, 2, 1)).tobytes()


def encode(samples: np.ndarray, codec: str = CODEC) -> bytes:
    """Compressed bytes of a (channels, n) block, stored as float32 little-endian (the wire's
    type; float64 input is cast, so the caller should pass what the edge sent)."""
    raw = _shuffled(samples)
    if codec == ZSTD:
        return _zstd_c().compress(raw)
    if codec == ZLIB:
        return zlib.compress(raw, 1)
    raise CodecError(f"unknown sample codec {codec!r} (this build writes {', '.join(CODECS)})")


def _inflate(data: bytes, codec: str, size: int) -> bytes:
    if codec == ZSTD:
        try:
            declared = zstandard.frame_content_size(data)
            if declared != size:  # checked before decompressing: a corrupt header cannot make it allocate
                raise CodecError(f"sample block holds {declared} bytes, expected {size}")
            return _zstd_d().decompress(data)
        except zstandard.ZstdError as exc:
            raise CodecError(f"corrupt sample block: {exc}") from None
    try:
        return zlib.decompress(data)
    except zlib.error as exc:
        raise CodecError(f"corrupt sample block: {exc}") from None


def decode(data: bytes, channels: int, n: int, codec: str = CODEC) -> np.ndarray:
    """The float32 (channels, n) block that :func:`encode` compressed; :class:`CodecError` when the
    codec is unknown or the bytes do not hold ``channels`` x ``n`` samples."""
    if codec not in CODECS:
        raise CodecError(f"unknown sample codec {codec!r} (this build reads {', '.join(CODECS)})")
    size = 4 * channels * n
    raw = _inflate(bytes(data), codec, size)
    if len(raw) != size:
        raise CodecError(f"sample block holds {len(raw)} bytes, expected {size} "
                         f"({channels} channels x {n} samples x 4)")
    shuffled = np.frombuffer(raw, np.uint8).reshape(channels, 4, n)
    d = np.ascontiguousarray(shuffled.transpose(0, 2, 1)).view("<u4").reshape(channels, n)
    u = np.cumsum(d, axis=1, dtype=np.uint32)  # wraps modulo 2**32 like the encoder's differences
    return u.view("<f4")


class CodecError(ValueError):
    """A stored block that cannot be decoded; the message names the problem."""
