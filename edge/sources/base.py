"""What every acquisition source hands the edge pipeline, and the unit conversions at the edge.

A source is anything with a sampling frequency ``fs`` [Hz] and a ``chunks()`` iterator of
:class:`Chunk` (x, y displacement in metres, the raw keyphasor signal in its own units). Samples are
contiguous: chunk k+1 starts one sample period after chunk k ends, so time is the sample index / fs.

Units are converted here and nowhere else ("SI inside"):

    m, mm, um, mil, ...  x_m = v * scale    (the table of :mod:`schemas.units`, shared with
                                            service.ident.io)
    V                    x_m = v / S        S: probe sensitivity [V/m] (a typical eddy-current
                                            probe: 7.87 V/mm)
"""
from __future__ import annotations

import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from schemas.units import DISPLACEMENT_TO_M

UNIT_SCALE_TO_M = DISPLACEMENT_TO_M   # the one table (schemas.units), under the edge's old name
DEFAULT_SENSITIVITY_V_PER_MM = 7.87  # API 670 proximity probe, 200 mV/mil


@dataclass(frozen=True)
class Chunk:
    """Contiguous samples: ``x``, ``y`` [m], ``key`` raw keyphasor signal (any unit)."""

    x: np.ndarray
    y: np.ndarray
    key: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.x)
        if len(self.y) != n or len(self.key) != n:
            raise ValueError(f"chunk channels differ in length: x {n}, y {len(self.y)}, key {len(self.key)}")

    def __len__(self) -> int:
        return len(self.x)


class Source(Protocol):
    fs: float

    def chunks(self) -> Iterator[Chunk]: ...


def to_metres(values: np.ndarray, unit: str, sensitivity_v_per_mm: float | None = None) -> np.ndarray:
    """Displacement in metres from ``values`` in ``unit`` (m, mm, um, mil, or V with a sensitivity).

    For volts, ``x_m = v / (S_mm * 1e3)`` with ``S_mm`` the probe sensitivity [V/mm].
    """
    v = np.asarray(values, dtype=np.float64)
    if unit in UNIT_SCALE_TO_M:
        return v * UNIT_SCALE_TO_M[unit]
    if unit == "V":
        s = DEFAULT_SENSITIVITY_V_PER_MM if sensitivity_v_per_mm is None else float(sensitivity_v_per_mm)
        if not np.isfinite(s) or s == 0:
            raise ValueError(f"probe sensitivity must be a finite non-zero V/mm, not {sensitivity_v_per_mm!r}")
        return v / (s * 1e3)
    raise ValueError(f"unknown displacement unit {unit!r}; use one of {', '.join(DISPLACEMENT_TO_M)}, V")


def from_metres(values: np.ndarray, unit: str, sensitivity_v_per_mm: float | None = None) -> np.ndarray:
    """Inverse of :func:`to_metres` (for writing test and recording files)."""
    one = to_metres(np.array([1.0]), unit, sensitivity_v_per_mm)[0]
    return np.asarray(values, dtype=np.float64) / one


class ArraySource:
    """A source over whole arrays already in memory, cut into chunks of ``chunk`` samples."""

    def __init__(self, fs: float, x: np.ndarray, y: np.ndarray, key: np.ndarray, chunk: int = 1024):
        if not (np.isfinite(fs) and fs > 0):
            raise ValueError(f"sampling frequency must be a positive number of Hz, not {fs!r}")
        if chunk <= 0:
            raise ValueError(f"chunk size must be positive, not {chunk}")
        self.fs = float(fs)
        self._x, self._y, self._key = (np.asarray(a, dtype=np.float64) for a in (x, y, key))
        Chunk(self._x, self._y, self._key)  # length check
        self._chunk = int(chunk)

    def __len__(self) -> int:
        return len(self._x)

    def chunks(self) -> Iterator[Chunk]:
        for i in range(0, len(self._x), self._chunk):
            s = slice(i, i + self._chunk)
            yield Chunk(self._x[s], self._y[s], self._key[s])


def paced(chunks: Iterable[Chunk], fs: float, rate: float = 1.0, clock=time.monotonic, sleep=time.sleep) -> Iterator[Chunk]:
    """Yield each chunk no earlier than its last sample's time / ``rate`` after the start.

    ``rate`` 1 is real time, 10 ten times faster; ``rate`` <= 0 or inf means as fast as possible.
    """
    if rate is None or rate <= 0 or not np.isfinite(rate):
        yield from chunks
        return
    start = clock()
    n = 0
    for c in chunks:
        n += len(c)
        delay = start + n / (fs * rate) - clock()
        if delay > 0:
            sleep(delay)
        yield c
