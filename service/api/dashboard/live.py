"""Live pictures from window frames on the bus: a rolling waterfall and the latest orbit per point.

The store keeps poles, not samples, so spectra and orbits come from the raw window frames
(``pw/<site>/<machine>/<point>/win``) while someone looks: the first dashboard request for a machine
declares a subscriber for that machine only, and it is dropped again after ``IDLE_S`` without
requests, so an idle API does not carry the fleet's raw data.

Per window the spectrum of the whirl signal x + j y (two-sided: positive frequencies are forward
whirl, negative backward) is

    P(f) = |FFT(w (x + j y - mean))|^2 / (fs sum w^2)   [m^2/Hz], Hann window w,

kept as 10 log10 P with the window's speed, for the last ``DEPTH`` windows.
"""
from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from schemas import keys
from schemas.wire import WireError, decode_window

log = logging.getLogger("polewatch.api.dashboard")

DEPTH = 240  # windows kept per point for the waterfall
IDLE_S = 600.0  # drop a machine's subscriber after this long without dashboard requests [s]
ORBIT_SAMPLES = 512
MAX_BINS = 256  # spectra are decimated (max over neighbouring bins) to this many bins


def whirl_spectrum_db(x: np.ndarray, y: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """(frequencies [Hz] ascending, 10 log10 PSD [dB re 1 m^2/Hz]) of x + j y, Hann-windowed."""
    z = np.asarray(x, float) + 1j * np.asarray(y, float)
    z = z - z.mean()
    w = np.hanning(len(z))
    spec = np.fft.fftshift(np.fft.fft(w * z))
    psd = np.abs(spec) ** 2 / (fs * np.sum(w**2))
    f = np.fft.fftshift(np.fft.fftfreq(len(z), 1.0 / fs))
    return f, 10 * np.log10(np.maximum(psd, 1e-300))


def _decimate(f: np.ndarray, db: np.ndarray, bins: int) -> tuple[np.ndarray, np.ndarray]:
    if len(f) <= bins:
        return f, db
    k = int(np.ceil(len(f) / bins))
    n = len(f) // k * k
    return f[:n].reshape(-1, k).mean(1), db[:n].reshape(-1, k).max(1)


@dataclass
class _Point:
    freqs: list = field(default_factory=list)
    rows: deque = field(default_factory=lambda: deque(maxlen=DEPTH))
    orbit: dict | None = None


class LiveWindows:
    """Per-machine on-demand subscribers and the rolling per-point buffers they fill."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._points: dict[tuple[str, str, str], _Point] = {}
        self._subs: dict[tuple[str, str], list] = {}  # (site, machine) -> [subscriber, last request]

    def watch(self, zsession, site: str, machine: str) -> None:
        """Make sure windows of this machine are being received; drop idle machines."""
        now = time.monotonic()
        with self._lock:
            for key, (sub, last) in list(self._subs.items()):
                if now - last > IDLE_S:
                    del self._subs[key]
                    try:
                        sub.undeclare()
                    except Exception:  # noqa: BLE001 (cleanup: one dead subscriber must not stop the sweep)
                        pass
            if (site, machine) in self._subs:
                self._subs[(site, machine)][1] = now
                return
        expr = f"{keys.ROOT}/{site}/{machine}/*/win"
        sub = zsession.declare_subscriber(expr, self._on_window)
        with self._lock:
            raced = (site, machine) in self._subs  # two first requests at once: keep one subscriber
            if not raced:
                self._subs[(site, machine)] = [sub, now]
        if raced:
            sub.undeclare()

    def close(self) -> None:
        with self._lock:
            subs, self._subs = list(self._subs.values()), {}
        for sub, _ in subs:
            try:
                sub.undeclare()
            except Exception:  # noqa: BLE001 (cleanup on close: undeclare the others all the same)
                pass

    def _on_window(self, sample) -> None:  # runs on a Zenoh thread
        try:
            header, data = decode_window(sample.payload.to_bytes())
            self.add(header, data)
        except (WireError, ValueError) as exc:
            log.debug("dashboard ignored a window: %s", exc)

    def add(self, header, data: np.ndarray) -> None:
        """Add one decoded window (header, samples (channels, n))."""
        if "x" not in header.channels or "y" not in header.channels:
            return
        ix, iy = header.channels.index("x"), header.channels.index("y")
        if header.units[ix] != "m" or header.units[iy] != "m":
            return
        x, y = data[ix].astype(float), data[iy].astype(float)
        f, db = _decimate(*whirl_spectrum_db(x, y, header.fs), MAX_BINS)
        row = {"t_ns": header.t0_ns, "seq": header.seq, "speed_rpm": header.speed_rpm, "state": header.state.value,
               "ok": header.ok, "psd_db": np.round(db, 2).tolist()}
        step = max(1, len(x) // ORBIT_SAMPLES)
        orbit = {"t_ns": header.t0_ns, "speed_rpm": header.speed_rpm, "fs": header.fs / step,
                 "x_um": np.round(x[::step] * 1e6, 4).tolist(), "y_um": np.round(y[::step] * 1e6, 4).tolist()}
        with self._lock:
            pt = self._points.setdefault((header.site, header.machine, header.point), _Point())
            freqs = np.round(f, 4).tolist()
            if freqs != pt.freqs:  # fs or window length changed: the old rows no longer line up
                pt.freqs = freqs
                pt.rows.clear()
            pt.rows.append(row)
            pt.orbit = orbit

    def snapshot(self, site: str, machine: str) -> list[dict]:
        with self._lock:
            return [
                {"point": k[2], "freqs_hz": p.freqs, "rows": list(p.rows), "orbit": p.orbit}
                for k, p in sorted(self._points.items()) if k[:2] == (site, machine)
            ]


def install(app) -> None:
    app.state.dashboard_live = LiveWindows()


def watch_machine(app, site: str, machine: str) -> bool:
    """Subscribe to the machine's windows if the API has a Zenoh session; False if it has none."""
    presence = getattr(app.state, "presence", None)
    buf = getattr(app.state, "dashboard_live", None)
    zs = getattr(presence, "session", None)
    if buf is None or zs is None:
        return False
    try:
        buf.watch(zs, site, machine)
    except Exception as exc:  # noqa: BLE001 (a closing session must not turn a page load into a 500)
        log.warning("dashboard could not subscribe to %s/%s windows: %s", site, machine, exc)
        return False
    return True
