"""Source chunks -> keyphasor -> windows -> quality and transient state: the pure edge pipeline.

No I/O: :class:`Frontend` turns chunks into :class:`Draft` windows (a complete
:class:`schemas.wire.WindowHeader` but for ``seq``, which the agent assigns to published windows so
that seqs are gapless), so every step can be tested without Zenoh.

The published channels are ``x``, ``y`` [m] and ``angle`` [rad], the shaft angle from the keyphasor
(0 at the pulse, wrapped to [0, 2 pi)); ``speed_rpm`` is the window mean of the keyphasor speed.
"""
from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime

import numpy as np

from edge.capture import CaptureConfig, Decision, TransientCapture
from edge.keyphasor import KeyOutput, Keyphasor
from edge.sources.base import Chunk
from edge.windowing import QualityConfig, Windower, assess
from schemas.keys import check_name
from schemas.wire import Quality, TransientState

CHANNELS = ["x", "y", "angle"]
UNITS = ["m", "m", "rad"]


@dataclass(frozen=True)
class Draft:
    """A window ready to publish, but for its sequence number."""

    start: int  # global sample index
    t0_ns: int
    fs: float
    samples: np.ndarray  # (3, n) x [m], y [m], angle [rad]
    speed_rpm: float
    state: TransientState
    quality: list[Quality]
    run_id: str | None
    keep: bool

    def wire_fields(self) -> dict:
        """WindowHeader fields but site, machine, point and seq."""
        return dict(t0_ns=self.t0_ns, fs=self.fs, n=self.samples.shape[1], channels=CHANNELS, units=UNITS,
                    speed_rpm=self.speed_rpm, state=self.state, quality=self.quality, run_id=self.run_id)

    def header_fields(self, site: str, machine: str, point: str, seq: int) -> dict:
        return dict(site=site, machine=machine, point=point, seq=seq, **self.wire_fields())


def _iso(ns: int) -> str:
    return datetime.fromtimestamp(ns / 1e9, tz=UTC).strftime("%Y%m%dT%H%M%S.%fZ")


class Frontend:
    """Chunks in (:meth:`feed`, then :meth:`flush` at the end), drafts out, in sample order."""

    def __init__(self, fs: float, *, machine: str = "m", start_ns: int = 0, size: int = 512, hop: int | None = None,
                 keyphasor: dict | None = None, capture: CaptureConfig = CaptureConfig(),
                 quality: QualityConfig = QualityConfig()):
        self.fs = float(fs)
        self.machine = check_name("machine", machine)
        self.start_ns = int(start_ns)
        self.keyphasor = Keyphasor(self.fs, **(keyphasor or {}))
        self.windower = Windower(size, hop)
        self.capture = TransientCapture(capture)
        self.quality = quality
        self._xy = np.zeros((2, 0))
        self.windows = 0
        self.kept = 0

    def _windows(self, k: KeyOutput) -> list[Draft]:
        m = len(k)
        if m == 0:
            return []
        xy, self._xy = self._xy[:, :m], self._xy[:, m:]
        out = []
        for w in self.windower.feed(x=xy[0], y=xy[1], angle=k.angle, speed=k.speed_rpm, kflags=k.flags):
            d = w.data
            speed = float(np.mean(d["speed"]))
            t = w.start / self.fs
            dec: Decision = self.capture.update(t, speed)
            run_id = None
            if dec.run_start is not None:
                run_id = f"{self.machine}:{dec.state.value}:{_iso(self.start_ns + int(round(dec.run_start * 1e9)))}"
            out.append(Draft(
                start=w.start,
                t0_ns=self.start_ns + int(round(w.start * 1e9 / self.fs)),
                fs=self.fs,
                samples=np.vstack((d["x"], d["y"], d["angle"])),
                speed_rpm=max(speed, 0.0),
                state=dec.state,
                quality=assess(d["x"], d["y"], d["kflags"], self.quality),
                run_id=run_id,
                keep=dec.keep,
            ))
            self.windows += 1
            self.kept += dec.keep
        return out

    def feed(self, chunk: Chunk) -> list[Draft]:
        self._xy = np.hstack((self._xy, np.vstack((chunk.x, chunk.y))))
        return self._windows(self.keyphasor.feed(chunk.key))

    def flush(self) -> list[Draft]:
        return self._windows(self.keyphasor.flush())
