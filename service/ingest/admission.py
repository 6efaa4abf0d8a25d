"""Frame admission: what the worker lets onto its queue, and into a batch (issue #18).

Before this module any Zenoh peer could have a frame stored as another machine's window, create
machines by the thousand, fail a whole batch with one ``fs: Infinity`` and fill the worker's memory
with 15 MiB frames. Now every frame, on the Zenoh thread and before it is queued
(:meth:`Admission.take`), must

1. fit ``max_frame_bytes`` (checked on the payload's length, before it is copied);
2. arrive on a key ``pw/<site>/<machine>/<point>/win`` whose names are safe
   (:func:`schemas.keys.check_name`: 1-64 of ``[A-Za-z0-9_.-]``);
3. decode (:func:`schemas.wire.decode_window`) with a header naming exactly that site, machine
   and point (a *spoofed* frame names another);
4. pass :func:`check_window` (finite fs in [1 Hz, 1 MHz], sizes, names, times that fit the store);
5. belong to a machine the worker may register (:class:`Registry`: ``known`` only machines already
   in the store, ``auto`` new ones too; new machines and points at most ``register_rate`` per
   second, a burst of ``register_burst``);
6. find room in the byte budget (:class:`ByteBudget`): at most ``queue_bytes`` queued or in
   process, at most ``source_share`` of it for one machine. The Zenoh callback waits up to
   ``wait_s`` for room (back-pressure: the publishers' BLOCK congestion control slows them), then
   refuses the frame. A refused frame is never acknowledged, so an honest edge's store-and-forward
   buffer sends it again later: delay, no loss.

Each refusal is counted by reason in :class:`AdmissionStats`. Inside the batch,
:meth:`Admission.check` runs :func:`check_window` again (for frames handed to
``Worker.process_batch`` directly), flags a window with non-finite samples ``nan`` (so it is
stored not-OK, never identified) and computes the window digest its ack will name
(:meth:`Admission.ack`, :mod:`schemas.epoch`). A bad frame is dropped alone; the batch goes on.
"""
from __future__ import annotations

import logging
import math
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from schemas import keys
from schemas.epoch import window_digest
from schemas.wire import AckFrame, Quality, WindowHeader, WireError, decode_window

log = logging.getLogger("polewatch.worker.admission")

__all__ = [
    "REGISTER_MODES",
    "Admission",
    "AdmissionConfig",
    "AdmissionStats",
    "ByteBudget",
    "Registry",
    "check_window",
    "parse_window_key",
]

REGISTER_MODES = ("auto", "known")
FS_MIN_HZ, FS_MAX_HZ = 1.0, 1e6
MAX_CHANNELS = 16
CHANNEL_LEN = 16  # poles.channel is String(16)
RUN_ID_LEN = 128  # runs.run_key is String(128)
INT64 = 2**63


@dataclass(frozen=True)
class AdmissionConfig:
    register: str = "auto"           # "known" at plants (the CLI default); "auto" in the demo and benches
    register_rate: float = 5.0       # new machines/points per second, sustained
    register_burst: int = 50         # ... and in one burst
    max_points_per_machine: int = 64
    max_frame_bytes: int = 4 * 1024 * 1024
    queue_bytes: int = 64 * 1024 * 1024  # frames queued or being processed [bytes]
    source_share: float = 0.25       # most of queue_bytes one (site, machine) may hold
    wait_s: float = 0.5              # the Zenoh callback waits this long for room, then refuses [s]
    refresh_s: float = 1.0           # ``known``: re-read the store's machines at most this often [s]

    def __post_init__(self) -> None:
        if self.register not in REGISTER_MODES:
            raise ValueError(f"register must be one of {REGISTER_MODES}, not {self.register!r}")
        if not (self.register_rate >= 0 and math.isfinite(self.register_rate)) or self.register_burst < 0:
            raise ValueError(f"register rate/burst must be finite and >= 0, got {self.register_rate}, {self.register_burst}")
        if not 0 < self.max_frame_bytes <= self.queue_bytes:
            raise ValueError(f"need 0 < max_frame_bytes ({self.max_frame_bytes}) <= queue_bytes ({self.queue_bytes})")
        if not 0 < self.source_share <= 1:
            raise ValueError(f"source_share must be in (0, 1], not {self.source_share}")


@dataclass
class AdmissionStats:
    admitted: int = 0
    oversize: int = 0        # frame larger than max_frame_bytes
    bad_key: int = 0         # key not pw/<site>/<machine>/<point>/win with safe names
    malformed: int = 0       # did not decode
    spoofed: int = 0         # header names another site/machine/point than its key
    invalid: int = 0         # decoded but refused by check_window (fs, sizes, names, times)
    unknown_machine: int = 0  # register=known and the machine is not in the store
    rate_limited: int = 0    # a new machine/point over the registration rate, or the point cap
    busy: int = 0            # no room in the byte budget within wait_s
    registered: int = 0      # new machines/points let in
    nan_flagged: int = 0     # windows with non-finite samples marked ``nan`` (stored not-OK)
    queued_bytes: int = 0
    peak_queued_bytes: int = 0
    last_refusal: str | None = None

    def as_dict(self) -> dict:
        return asdict(self)

    @property
    def refused(self) -> int:
        return (self.oversize + self.bad_key + self.malformed + self.spoofed + self.invalid + self.unknown_machine
                + self.rate_limited + self.busy)


def parse_window_key(key: str) -> tuple[str, str, str]:
    """'pw/site/machine/point/win' -> (site, machine, point), every name checked; ValueError otherwise."""
    parts = str(key).split("/")
    if len(parts) != 5 or parts[0] != keys.ROOT or parts[4] != "win":
        raise ValueError(f"not a window key: {key!r}")
    return (keys.check_name("site", parts[1]), keys.check_name("machine", parts[2]), keys.check_name("point", parts[3]))


def _safe(kind: str, value: str, limit: int) -> str | None:
    if len(value) > limit:
        return f"{kind} {value[:32]!r}... longer than {limit} characters"
    try:
        keys.check_name(kind, value)
    except ValueError as exc:
        return str(exc)
    return None


def check_window(header: WindowHeader, samples: np.ndarray) -> str | None:
    """None when a decoded window may join a batch, else the problem (one sentence).

    Refused: fs not finite or outside [1 Hz, 1 MHz]; more than 16 channels; samples not of shape
    (channels, n); channel names not 1-16 safe characters; units not 1-16 safe characters or
    a speed that is not finite or above 10^6 rpm; a run id over 128 characters; a window end
    ``t0_ns + n / fs * 1e9`` or a seq or epoch that does not fit a signed 64-bit integer. Names
    of site/machine/point are checked as in :func:`schemas.keys.check_name`.
    """
    for kind, value in (("site", header.site), ("machine", header.machine), ("point", header.point)):
        if (problem := _safe(kind, value, 64)) is not None:
            return problem
    fs = header.fs
    if not (math.isfinite(fs) and FS_MIN_HZ <= fs <= FS_MAX_HZ):
        return f"fs {fs!r} Hz is not a finite rate in [{FS_MIN_HZ:g}, {FS_MAX_HZ:g}] Hz"
    if len(header.channels) > MAX_CHANNELS:
        return f"{len(header.channels)} channels, at most {MAX_CHANNELS}"
    if samples.shape != (len(header.channels), header.n):
        return f"samples of shape {samples.shape}, header promises ({len(header.channels)}, {header.n})"
    for kind, names in (("channel", header.channels), ("unit", header.units)):
        for name in names:
            if (problem := _safe(kind, name, CHANNEL_LEN)) is not None:
                return problem
    if not (math.isfinite(header.speed_rpm) and header.speed_rpm <= 1e6):
        return f"speed {header.speed_rpm!r} rpm is not a finite speed up to 1e6 rpm"
    if header.run_id is not None and len(header.run_id) > RUN_ID_LEN:
        return f"run id of {len(header.run_id)} characters, at most {RUN_ID_LEN}"
    if not (header.seq < INT64 and header.epoch < INT64 and header.t0_ns + header.n / fs * 1e9 < INT64):
        return "seq, epoch or window end time beyond a signed 64-bit integer"
    return None


class ByteBudget:
    """Bytes of frames queued or in process: at most ``total``, at most ``per_source`` per source.

    :meth:`acquire` waits up to ``timeout`` seconds for room. A frame larger than the share of
    its source still passes when that source holds nothing (it already fits ``max_frame_bytes``).
    """

    def __init__(self, total: int, per_source: int):
        self.total, self.per_source = int(total), int(per_source)
        self.used = 0
        self.peak = 0
        self._by: dict[object, int] = {}
        self._cond = threading.Condition()

    def _fits(self, source: object, n: int) -> bool:
        held = self._by.get(source, 0)
        return (self.used == 0 or self.used + n <= self.total) and (held == 0 or held + n <= self.per_source)

    def acquire(self, source: object, n: int, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        with self._cond:
            while not self._fits(source, n):
                wait = deadline - time.monotonic()
                if wait <= 0:
                    return False
                self._cond.wait(wait)
            self.used += n
            self.peak = max(self.peak, self.used)
            self._by[source] = self._by.get(source, 0) + n
            return True

    def release(self, source: object, n: int) -> None:
        with self._cond:
            self.used -= n
            left = self._by.get(source, 0) - n
            if left > 0:
                self._by[source] = left
            else:
                self._by.pop(source, None)
            self._cond.notify_all()


class Registry:
    """Which (site, machine, point) the worker may store: ``known`` ones always; new ones under
    ``register="auto"`` (a new machine) or on a known machine (a new point), each taking a token of
    a bucket refilled at ``rate`` per second up to ``burst``, and at most ``max_points`` points per
    machine. ``load_known()`` returns the store's (site, machine, point) triples and (site, machine)
    pairs; it is read at start and again, at most every ``refresh_s``, when an unknown name comes.
    """

    def __init__(self, mode: str, rate: float, burst: int, max_points: int,
                 load_known: Callable[[], tuple[set, set]] | None, refresh_s: float = 1.0,
                 clock: Callable[[], float] = time.monotonic):
        self.mode, self.rate, self.burst, self.max_points = mode, float(rate), int(burst), int(max_points)
        self._load, self.refresh_s, self._clock = load_known, float(refresh_s), clock
        self._points: set[tuple[str, str, str]] = set()
        self._machines: dict[tuple[str, str], int] = {}  # (site, machine) -> points known
        self._tokens = float(burst)
        self._t = clock()
        self._loaded_at: float | None = None
        self._lock = threading.Lock()
        self.refresh()

    def refresh(self) -> None:
        if self._load is None:
            return
        try:
            points, machines = self._load()
        except Exception as exc:  # noqa: BLE001 (the store is down or not migrated yet: try again on the next miss)
            log.warning("could not read the known machines from the store: %s", exc)
            self._loaded_at = self._clock()
            return
        self._loaded_at = self._clock()
        self._points |= set(points)
        for m in machines:
            self._machines.setdefault(tuple(m), 0)
        counts: dict[tuple[str, str], int] = {}
        for s, m, _ in self._points:
            counts[(s, m)] = counts.get((s, m), 0) + 1
        self._machines.update(counts)

    def _take_token(self) -> bool:
        now = self._clock()
        self._tokens = min(float(self.burst), self._tokens + (now - self._t) * self.rate)
        self._t = now
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            return True
        return False

    def allow(self, site: str, machine: str, point: str) -> str | None:
        """None if frames of this point may be stored, else "unknown_machine" or "rate_limited"."""
        key = (site, machine, point)
        with self._lock:
            if key in self._points:
                return None
            if (site, machine) not in self._machines and self.mode == "known" and self._load is not None:
                if self._loaded_at is None or self._clock() - self._loaded_at >= self.refresh_s:
                    self.refresh()  # registered meanwhile (polewatch register)?
                if key in self._points:
                    return None
            known_machine = (site, machine) in self._machines
            if not known_machine and self.mode == "known":
                return "unknown_machine"
            if self._machines.get((site, machine), 0) >= self.max_points or not self._take_token():
                return "rate_limited"
            self._points.add(key)
            self._machines[(site, machine)] = self._machines.get((site, machine), 0) + 1
            return "registered"


class Admission:
    """The worker's admission (see the module docstring). ``load_known``: see :class:`Registry`."""

    DIGESTS = 65536  # acks waiting for their window's store (bounded: a failed store's entry ages out)

    def __init__(self, config: AdmissionConfig | None = None, load_known: Callable[[], tuple[set, set]] | None = None):
        self.config = c = config or AdmissionConfig()
        self.stats = AdmissionStats()
        self.budget = ByteBudget(c.queue_bytes, max(c.max_frame_bytes, int(c.queue_bytes * c.source_share)))
        self.registry = Registry(c.register, c.register_rate, c.register_burst, c.max_points_per_machine,
                                 load_known, c.refresh_s)
        self._held: dict[int, tuple[tuple[str, str], int]] = {}  # id(frame) -> (source, bytes)
        self._digests: OrderedDict[tuple, str] = OrderedDict()
        self._lock = threading.Lock()

    def _refuse(self, reason: str, key: object, detail: str) -> None:
        with self._lock:
            setattr(self.stats, reason, getattr(self.stats, reason) + 1)
            self.stats.last_refusal = f"{reason}: {key}: {detail}"
        log.warning("refused frame on %s (%s): %s", key, reason, detail)

    # -- on the Zenoh thread -----------------------------------------------------------------------
    def take(self, sample) -> bytes | None:
        """The frame bytes of a Zenoh sample if admitted (its bytes then count against the budget
        until :meth:`release`), else None (refused and counted). May wait up to ``wait_s``."""
        size = len(sample.payload)
        key = str(sample.key_expr)
        if size > self.config.max_frame_bytes:
            self._refuse("oversize", key, f"{size} bytes, at most {self.config.max_frame_bytes}")
            return None
        frame = sample.payload.to_bytes()
        return frame if self.admit(key, frame) else None

    def admit(self, key: str, frame: bytes) -> bool:
        """Steps 1-6 of the module docstring for ``frame`` received on ``key``; True if admitted."""
        c = self.config
        if len(frame) > c.max_frame_bytes:
            self._refuse("oversize", key, f"{len(frame)} bytes, at most {c.max_frame_bytes}")
            return False
        try:
            site, machine, point = parse_window_key(key)
        except ValueError as exc:
            self._refuse("bad_key", repr(key)[:80], str(exc))
            return False
        try:
            header, samples = decode_window(frame)
        except WireError as exc:
            self._refuse("malformed", key, str(exc))
            return False
        if (header.site, header.machine, header.point) != (site, machine, point):
            self._refuse("spoofed", key, f"header names {header.site!r}/{header.machine!r}/{header.point!r}")
            return False
        if (problem := check_window(header, samples)) is not None:
            self._refuse("invalid", key, problem)
            return False
        verdict = self.registry.allow(site, machine, point)
        if verdict in ("unknown_machine", "rate_limited"):
            self._refuse(verdict, key, "not in the store (register=known)" if verdict == "unknown_machine"
                         else "over the registration rate or the point limit")
            return False
        if verdict == "registered":
            with self._lock:
                self.stats.registered += 1
            log.info("registering %s/%s/%s from the bus", site, machine, point)
        if not self.budget.acquire((site, machine), len(frame), c.wait_s):
            self._refuse("busy", key, f"no room for {len(frame)} bytes within {c.wait_s:g} s "
                         f"({self.budget.used} of {self.budget.total} bytes queued)")
            return False
        with self._lock:
            self._held[id(frame)] = ((site, machine), len(frame))
            self.stats.admitted += 1
            self.stats.queued_bytes = self.budget.used
            self.stats.peak_queued_bytes = self.budget.peak
        return True

    def release(self, frames: list[bytes]) -> None:
        """These frames left the worker (stored, refused or failed): give their bytes back."""
        with self._lock:
            held = [self._held.pop(id(f), None) for f in frames]
        for h in held:
            if h is not None:
                self.budget.release(*h)
        with self._lock:
            self.stats.queued_bytes = self.budget.used

    # -- in the batch ------------------------------------------------------------------------------
    def check(self, header: WindowHeader, samples: np.ndarray) -> tuple[WindowHeader, str | None]:
        """(header, None) for a window that may join the batch (flagged ``nan`` when a sample is
        not finite), or (header, problem) for one to drop alone (counted ``invalid``)."""
        problem = check_window(header, samples)
        if problem is not None:
            self._refuse("invalid", f"{header.site}/{header.machine}/{header.point}#{header.seq}", problem)
            return header, problem
        if Quality.nan not in header.quality and not np.isfinite(samples).all():
            header = header.model_copy(update={"quality": [*header.quality, Quality.nan]})
            with self._lock:
                self.stats.nan_flagged += 1
        digest = window_digest(header.site, header.machine, header.point, header.epoch, header.seq, header.t0_ns,
                               np.ascontiguousarray(samples, dtype="<f4"))
        with self._lock:
            self._digests[(header.site, header.machine, header.point, header.epoch, header.seq)] = digest
            while len(self._digests) > self.DIGESTS:
                self._digests.popitem(last=False)
        return header, None

    def ack(self, header: WindowHeader) -> AckFrame:
        """The ack of a stored (or duplicate) window: its point, epoch, seq and digest."""
        with self._lock:
            digest = self._digests.pop((header.site, header.machine, header.point, header.epoch, header.seq), "")
        return AckFrame(point=header.point, seqs=[header.seq], epoch=header.epoch, digests=[digest])
