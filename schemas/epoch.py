"""Edge incarnations and window digests (issue #18).

An edge's *epoch* is a random 63-bit id chosen when its store-and-forward buffer file is created
and kept in it. Every frame header carries it (:attr:`schemas.wire.WindowHeader.epoch`), the store
keys windows by (point, epoch, seq), and every ack names it: an edge restarted with a new buffer
file starts its seqs at 0 again without colliding with what an older incarnation stored. Epoch 0
is reserved for frames from before epochs existed (and buffer files created before them).

A window's *digest* binds an ack to the window's content: SHA-256 (first 128 bits; SHA-256 has
CPU instructions where BLAKE2b has none: 13 against 18-30 us per 4 KiB frame here) over the identity line
``site/machine/point/epoch/seq/t0_ns`` and the raw float32 sample block. It does not change when
the edge re-sends the window marked ``replayed``. The edge deletes a buffered window only for an
ack whose (epoch, seq, digest) equals what it sent, so an ack forged without having seen the
window (a guessed seq, an old epoch) deletes nothing. It is not a MAC: a peer that can subscribe to
the windows can compute it, which is what the Zenoh ACL (only workers read windows and write acks)
is for.
"""
from __future__ import annotations

import hashlib
import json
import secrets
import struct

__all__ = ["frame_digest", "frame_identity", "new_epoch", "window_digest"]


def new_epoch() -> int:
    """A random epoch in [1, 2**63) (fits a signed BIGINT; 0 means "none")."""
    return secrets.randbits(63) or 1


def window_digest(site: str, machine: str, point: str, epoch: int, seq: int, t0_ns: int, body) -> str:
    """Hex of the first 128 bits of SHA-256 over the identity line and ``body`` (the sample block:
    bytes, memoryview or a C-contiguous little-endian float32 array)."""
    h = hashlib.sha256(f"{site}/{machine}/{point}/{int(epoch)}/{int(seq)}/{int(t0_ns)}\n".encode())
    h.update(memoryview(body).cast("B"))
    return h.hexdigest()[:32]


def frame_digest(frame: bytes | memoryview) -> str:
    """:func:`window_digest` of an encoded frame (the layout of :mod:`schemas.wire`); raises
    ValueError on a frame that is not one."""
    return frame_identity(frame)[1]


def frame_identity(frame: bytes | memoryview) -> tuple[int, str]:
    """(epoch, digest) of an encoded frame, reading only its header fields and sample block (one
    JSON parse of the header); raises ValueError on a frame that is not one."""
    buf = memoryview(frame)
    if len(buf) < 8:
        raise ValueError(f"frame of {len(buf)} bytes has no header")
    (hlen,) = struct.unpack_from("<I", buf, 4)
    if 8 + hlen > len(buf):
        raise ValueError(f"header length {hlen} does not fit a frame of {len(buf)} bytes")
    head = json.loads(bytes(buf[8 : 8 + hlen]))
    try:
        epoch = int(head.get("epoch", 0))
        return epoch, window_digest(head["site"], head["machine"], head["point"], epoch, head["seq"], head["t0_ns"],
                                    buf[8 + hlen :])
    except (KeyError, TypeError, AttributeError) as exc:
        raise ValueError(f"not a window header: {exc!r}") from None
