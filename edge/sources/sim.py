"""Simulator source: a rotor model as if it were a probe pair and a keyphasor.

The source is written against one small protocol, :data:`ChunkFn`: a callable ``fn(n)`` returning a
mapping with at least ``x``, ``y`` [m] and ``key`` (the raw pulse train) for the next ``n`` samples.
Anything that simulates a run fits it: a stateful stream's bound method
(``service.physics.jeffcott.JeffcottStream.next``) as it is, :func:`run_chunks` a whole precomputed run
(``service.physics.simulate_run(...) -> t, x, y, key, speed``). Swapping the model is one line in
:func:`default_chunk_fn`.
"""
from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator, Mapping

import numpy as np

from edge.sources.base import Chunk

ChunkFn = Callable[[int], Mapping[str, np.ndarray] | None]  # None or empty = end of run


def run_chunks(x: np.ndarray, y: np.ndarray, key: np.ndarray) -> ChunkFn:
    """A :data:`ChunkFn` over a precomputed run (e.g. the arrays of ``simulate_run``)."""
    pos = [0]

    def fn(n: int):
        i = pos[0]
        if i >= len(x):
            return None
        pos[0] = i + n
        return {"x": x[i : i + n], "y": y[i : i + n], "key": key[i : i + n]}

    return fn


def default_chunk_fn(fs: float, seed: int | None = None, run_seconds: float = 140.0, **model) -> ChunkFn:
    """The model the ``sim`` source runs: the FE rotor when ``service.physics`` has it, else Jeffcott.

    FE rotor: ``simulate_run`` runs of ``run_seconds`` each, startup then coastdown, repeated (the
    rotor state restarts at each run; ``model`` keywords such as ``rig``, ``rpm_max``, ``faults``,
    ``noise`` go to ``simulate_run``). Jeffcott stop-gap: ``model`` keywords go to ``Jeffcott``
    (``f_n``, ``zeta``, ...) and ``speed``, a function t [s] -> Omega [rad/s].
    """
    from service import physics

    if hasattr(physics, "simulate_run"):
        profiles = itertools.cycle(["startup", "coastdown"])
        run_seed = itertools.count(0 if seed is None else seed)
        current: list[ChunkFn] = []

        def fn(n: int):
            while True:
                if current:
                    out = current[0](n)
                    if out is not None:
                        return out
                    current.clear()
                t, x, y, key, _speed = physics.simulate_run(profile=next(profiles), duration=run_seconds, fs=fs,
                                                            seed=next(run_seed) if seed is not None else None, **model)
                current.append(run_chunks(np.asarray(x), np.asarray(y), np.asarray(key)))

        return fn
    from service.physics.jeffcott import Jeffcott, JeffcottStream

    speed = model.pop("speed", None)
    rotor = Jeffcott(**model)
    stream = JeffcottStream(rotor, fs, seed=seed) if speed is None else JeffcottStream(rotor, fs, speed=speed, seed=seed)
    return stream.next


class SimSource:
    """``duration`` seconds (None: forever) of a simulated run at ``fs`` [Hz], ``chunk`` samples a time."""

    def __init__(self, fs: float = 512.0, duration: float | None = None, chunk: int = 512, fn: ChunkFn | None = None,
                 seed: int | None = None,
                 run_seconds: float = 140.0, **model):
        if not (np.isfinite(fs) and fs > 0):
            raise ValueError(f"sampling frequency must be a positive number of Hz, not {fs!r}")
        self.fs = float(fs)
        self.duration = duration
        self.chunk = int(chunk)
        self._fn = fn if fn is not None else default_chunk_fn(self.fs, seed=seed, run_seconds=run_seconds, **model)

    def chunks(self) -> Iterator[Chunk]:
        total = None if self.duration is None else int(round(self.duration * self.fs))
        done = 0
        while total is None or done < total:
            n = self.chunk if total is None else min(self.chunk, total - done)
            out = self._fn(n)
            if out is None or len(out["x"]) == 0:
                return
            c = Chunk(np.asarray(out["x"], float), np.asarray(out["y"], float), np.asarray(out["key"], float))
            done += len(c)
            yield c
