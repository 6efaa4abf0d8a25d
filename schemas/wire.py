"""Window frames on the wire (version 1).

A frame is

    offset  size  content
    0       4     magic b"PWW1"  (PoleWatch Window, format version 1)
    4       4     header length H, uint32 little-endian
    8       H     header, UTF-8 JSON of :class:`WindowHeader`
    8+H     4*C*N samples, float32 little-endian, channel-major (channel 0's N samples first)

Units travel in the header, one per channel. Inside PoleWatch displacement is in metres ("m"),
shaft angle in radians ("rad"); the edge converts um, mil or volts before it publishes. An
"angle" channel, when present, is the keyphasor-derived shaft angle interpolated between
once-per-turn pulses, the input of the ARX harmonic regressors.
"""
from __future__ import annotations

import json
import struct
from collections.abc import Iterable
from enum import Enum

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

MAGIC = b"PWW1"
WIRE_VERSION = 1
MAX_FRAME_BYTES = 16 * 1024 * 1024
MAX_HEADER_BYTES = 64 * 1024


class WireError(ValueError):
    """A frame that cannot be decoded; the message names the problem."""


class TransientState(str, Enum):
    stopped = "stopped"
    startup = "startup"
    steady = "steady"
    coastdown = "coastdown"
    unknown = "unknown"


class Quality(str, Enum):
    """Window quality flags: any flag makes the window not-OK for alarms."""

    nan = "nan"
    flatline = "flatline"
    clipping = "clipping"
    no_keyphasor = "no_keyphasor"
    missing_pulse = "missing_pulse"
    extra_pulse = "extra_pulse"
    gap_out_of_range = "gap_out_of_range"
    replayed = "replayed"  # informational: sent again from the store-and-forward buffer


INFORMATIONAL_FLAGS = frozenset({Quality.replayed})
TRANSIENT_STATES = frozenset({TransientState.startup, TransientState.coastdown})


def quality_ok(flags: Iterable[Quality]) -> bool:
    """True when no flag but an informational one is set: the window counts for identification
    and alarms (the one quality test; windows, pole frames and observations all use it)."""
    return not any(q not in INFORMATIONAL_FLAGS for q in flags)


class WindowHeader(BaseModel):
    model_config = ConfigDict(extra="forbid", use_enum_values=False)

    version: int = Field(WIRE_VERSION, description="wire format version")
    site: str
    machine: str
    point: str
    seq: int = Field(ge=0, description="sequence number per point, +1 per window")
    t0_ns: int = Field(ge=0, description="time of the first sample, UTC nanoseconds since the epoch")
    fs: float = Field(gt=0, description="sampling frequency [Hz]")
    n: int = Field(gt=0, description="samples per channel")
    channels: list[str] = Field(min_length=1)
    units: list[str] = Field(min_length=1)
    speed_rpm: float = Field(ge=0, description="mean shaft speed over the window [rpm]")
    state: TransientState = TransientState.unknown
    quality: list[Quality] = Field(default_factory=list)
    run_id: str | None = Field(None, description="transient (startup/coastdown) this window belongs to")
    # issue #18: the edge's incarnation (random, chosen when its buffer file was created); seqs are
    # unique per (point, epoch), so a new buffer never collides with old seqs. 0: frames from
    # before epochs existed.
    epoch: int = Field(0, ge=0, lt=2**63, description="edge incarnation id (0: none)")

    @model_validator(mode="after")
    def _check(self) -> WindowHeader:
        if self.version != WIRE_VERSION:
            raise ValueError(f"unsupported wire version {self.version}, this build reads {WIRE_VERSION}")
        if len(self.units) != len(self.channels):
            raise ValueError(f"{len(self.channels)} channels but {len(self.units)} units")
        if len(set(self.channels)) != len(self.channels):
            raise ValueError(f"duplicate channel names in {self.channels}")
        return self

    @property
    def ok(self) -> bool:
        return quality_ok(self.quality)

    @property
    def transient(self) -> bool:
        """Part of a startup or coastdown (its state, or the edge named its run): what the archive
        keeps whole and order vectors are kept for (issue #16)."""
        return bool(self.run_id) or self.state in TRANSIENT_STATES

    @property
    def t1_ns(self) -> int:
        """End of the window, UTC ns: ``t0_ns + n / fs`` (the time the next window starts)."""
        return self.t0_ns + round(self.n / self.fs * 1e9)

    @property
    def speed_rad_s(self) -> float:
        return self.speed_rpm * 2.0 * np.pi / 60.0


def encode_window(header: WindowHeader, samples: np.ndarray) -> bytes:
    """Frame bytes for ``samples`` of shape (channels, n)."""
    data = np.asarray(samples)
    if data.ndim != 2 or data.shape != (len(header.channels), header.n):
        raise WireError(f"samples shape {data.shape} does not match header ({len(header.channels)}, {header.n})")
    head = header.model_dump_json().encode()
    return MAGIC + struct.pack("<I", len(head)) + head + data.astype("<f4", copy=False).tobytes()


def decode_window(frame: bytes | bytearray | memoryview) -> tuple[WindowHeader, np.ndarray]:
    """(header, samples float32 (channels, n)); raises :class:`WireError` naming the problem."""
    buf = bytes(frame)
    if len(buf) > MAX_FRAME_BYTES:
        raise WireError(f"frame of {len(buf)} bytes exceeds the limit of {MAX_FRAME_BYTES}")
    if len(buf) < 8:
        raise WireError(f"frame of {len(buf)} bytes is shorter than the 8-byte preamble")
    if buf[:4] != MAGIC:
        raise WireError(f"bad magic {buf[:4]!r}, expected {MAGIC!r}")
    (hlen,) = struct.unpack_from("<I", buf, 4)
    if hlen > MAX_HEADER_BYTES or 8 + hlen > len(buf):
        raise WireError(f"header length {hlen} does not fit a frame of {len(buf)} bytes")
    try:
        header = WindowHeader.model_validate(json.loads(buf[8 : 8 + hlen]))
    except (ValueError, ValidationError) as exc:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        raise WireError(f"bad header: {exc}") from None
    body = buf[8 + hlen :]
    expected = 4 * len(header.channels) * header.n
    if len(body) != expected:
        raise WireError(f"sample block has {len(body)} bytes, header promises {expected}")
    samples = np.frombuffer(body, dtype="<f4").reshape(len(header.channels), header.n)
    return header, samples


class AckFrame(BaseModel):
    """Worker -> edge on ``pw/<site>/<machine>/<point>/ack``: these seqs are in the store.

    JSON. Duplicates are acknowledged too, so a replayed window leaves the edge buffer.
    """

    model_config = ConfigDict(extra="forbid")

    point: str
    seqs: list[int]
    # issue #18: the acknowledged windows' epoch and, per seq, schemas.epoch.window_digest of the
    # window: the edge deletes a buffered window only when all three match what it sent
    epoch: int = 0
    digests: list[str] = Field(default_factory=list)


class GapFrame(BaseModel):
    """Edge -> anyone on ``pw/<site>/<machine>/<point>/gap``: these seqs will never arrive.

    JSON. Sent when the store-and-forward buffer evicted unacknowledged windows (``buffer_full``),
    so a hole in the stored sequence is explained, never silent. Added for the edge (issue #5).
    """

    model_config = ConfigDict(extra="forbid")

    point: str
    first_seq: int
    last_seq: int
    reason: str
    evicted_total: int = Field(0, description="windows this agent has evicted since it started")
    epoch: int = Field(0, description="edge incarnation of these seqs (issue #18)")
