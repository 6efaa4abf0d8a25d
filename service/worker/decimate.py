"""One steady window in N per point, the points out of phase (issue #16).

The archive keeps one steady window a minute and the order hook one in ten. Choosing by
``seq % N == 0`` alone put the chosen windows of every machine in the same second whenever their
sequences are aligned (the edge agents of a site started together, the cluster bench): 1000
machines then archived 2000 windows in one second once a minute and fitted 2000 order vectors
every tenth second, and the alarm latency of the windows queued behind that burst went from ~200 ms
to ~700 ms at p99. A fixed phase per point, taken from a hash of its name, spreads the same work
evenly over the N seconds and keeps the rule stateless: the same windows after a restart or a
replay, one in N per point whatever the batching.
"""
from __future__ import annotations

import zlib
from functools import lru_cache

from schemas.wire import WindowHeader

__all__ = ["phase", "kept"]


@lru_cache(maxsize=65536)
def _crc(site: str, machine: str, point: str) -> int:
    # crc32, not hash(): Python salts str hashes per process, and two workers (or a restart) must agree
    return zlib.crc32(f"{site}/{machine}/{point}".encode())


def phase(site: str, machine: str, point: str, every: int) -> int:
    """The point's offset in [0, every): its windows with ``(seq + phase) % every == 0`` are kept."""
    return _crc(site, machine, point) % every


def kept(header: WindowHeader, every: int) -> bool:
    """Whether a steady window is one of its point's one-in-``every`` (0: none, 1: all)."""
    if every <= 0:
        return False
    return (header.seq + phase(header.site, header.machine, header.point, every)) % every == 0
