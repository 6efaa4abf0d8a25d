"""Pole features: one AR fit per window -> the pole nearest each reference frequency -> (f, zeta).

A window of a record is identified with :func:`service.ident.core.identify_window` (plain AR(p),
intercept, no tracking: each window stands alone). The pole *pattern* is made comparable between
windows by a fixed set of reference frequencies ("centres"): slot ``k`` holds the dominant
(least damped) complex pole of the frequencies nearer ``centres[k]`` than any other centre, or the
pole nearest the centre if there is none (:func:`slot_poles`); it becomes "mode k" of the window. The feature
vector is

    x = (f_hz@0, zeta@0, f_hz@1, zeta@1, ...)

with covariance C_obs from each pole's ``cov_fz`` (the identifier's propagation of Cov(phi)). That
is the representation :func:`service.alarms.classes.observation` builds from a pole frame, so the
same classes serve the alarm engine's distance rules. Every slot always holds a measured pole; no value is invented.

Centres, per data set (the *order* choice the physics suggests):

* bearings (CWRU, 12 kHz): faults excite the structural resonances of the housing, 0.5-6 kHz.
  AR(12) gives six pole pairs over that range; the six centres are learned from the training
  windows only (1-D k-means of all training pole frequencies) and are in Hz.
* rotors (WuHan, 2048 Hz): faults act near running speed and its harmonics. The record is
  decimated to 256 Hz and fitted with AR(8); the centres are 1X..4X (``unit='x'``, multiples of
  the record's shaft frequency), so they follow the speed.

The extraction recipe (:class:`FeatureSpec`) travels with the classes in ``ReferenceClass.source``
(:meth:`FeatureSpec.to_source` / :meth:`FeatureSpec.from_source`), so classes.json alone is enough to
classify new data.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy import signal

from schemas.optional import require
from schemas.poles import Pole
from service.alarms.classes import observation
from service.ident.core import IdentConfig, identify_window
from service.recognition.data import Record, windows

SOURCE_TAG = "polewatch-recognition/1"
METHODS = ("ls", "burg", "yule_walker", "covariance", "modified_covariance")


@dataclass(frozen=True)
class FeatureSpec:
    """How to turn a record into pole features.

    order: AR order p; window: samples per window (after decimation); decimate: integer factor
    applied before identification (1 = none); channel: record channel (CWRU 'de'/'fe');
    centres: reference frequencies, in Hz when ``unit == 'hz'``, in multiples of the shaft frequency
    when ``unit == 'x'``; hop: window step (default = window, no overlap); method: AR estimator, ``"ls"``
    (least squares with intercept through ``identify_window``) or one of the batch estimators of
    :mod:`service.ident.batch` (``"burg"``, ``"yule_walker"``, ``"covariance"``,
    ``"modified_covariance"``).
    """

    dataset: str
    order: int
    window: int
    centres: tuple[float, ...]
    unit: str = "hz"
    decimate: int = 1
    channel: str = "de"
    hop: int | None = None
    method: str = "ls"

    def __post_init__(self):
        if self.unit not in ("hz", "x"):
            raise ValueError(f"unit must be 'hz' or 'x', got {self.unit!r}")
        if len(self.centres) < 1 or any(b <= a for a, b in zip(self.centres, self.centres[1:])):
            raise ValueError(f"centres must be increasing values, got {self.centres}")
        if any(not c > 0 for c in self.centres):
            raise ValueError(f"centres must be positive, got {self.centres}")
        if self.order < 2 or self.window <= 4 * self.order:
            raise ValueError(f"need order >= 2 and window > 4 * order, got order {self.order}, window {self.window}")
        if self.decimate < 1:
            raise ValueError("decimate must be >= 1")
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")

    @property
    def n_slots(self) -> int:
        return len(self.centres)

    @property
    def features(self) -> list[str]:
        """Feature names in the alarm engine's grammar (``field@mode``)."""
        return [f"{q}@{k}" for k in range(self.n_slots) for q in ("f_hz", "zeta")]

    def centres_hz(self, shaft_hz: float) -> np.ndarray:
        e = np.asarray(self.centres, dtype=float)
        return e * shaft_hz if self.unit == "x" else e

    def to_source(self, note: str = "") -> str:
        """Compact text for ``ReferenceClass.source`` (<= 256 characters)."""
        centres = ",".join(f"{e:.6g}" for e in self.centres)
        s = (f"{SOURCE_TAG} ds={self.dataset} ch={self.channel} p={self.order} n={self.window} "
             f"dec={self.decimate} hop={self.hop or self.window} m={self.method} unit={self.unit} centres={centres}")
        if note:
            s += f" note={note.replace(' ', '_')}"
        if len(s) > 256:
            raise ValueError(f"feature spec does not fit in ReferenceClass.source: {s}")
        return s

    @classmethod
    def from_source(cls, source: str) -> FeatureSpec:
        """Inverse of :meth:`to_source`; raises ValueError when ``source`` is not one of ours."""
        parts = source.split()
        if not parts or parts[0] != SOURCE_TAG:
            raise ValueError(f"class source {source!r} was not written by {SOURCE_TAG}")
        kv = dict(p.split("=", 1) for p in parts[1:] if "=" in p)
        try:
            return cls(dataset=kv["ds"], channel=kv["ch"], order=int(kv["p"]), window=int(kv["n"]),
                       decimate=int(kv["dec"]), hop=int(kv["hop"]) if int(kv["hop"]) != int(kv["n"]) else None,
                       unit=kv["unit"], method=kv.get("m", "ls"),
                       centres=tuple(float(e) for e in kv["centres"].split(",")))
        except KeyError as exc:
            raise ValueError(f"class source {source!r} lacks {exc}") from None


def prepare(x: np.ndarray, fs: float, decimate: int) -> tuple[np.ndarray, float]:
    """Remove the mean and decimate by ``decimate`` (zero-phase FIR anti-alias filter)."""
    x = np.asarray(x, dtype=float) - np.mean(x)
    if decimate > 1:
        x = signal.decimate(x, decimate, ftype="fir", zero_phase=True)
        fs = fs / decimate
    return x, fs


def record_windows(rec: Record, spec: FeatureSpec, max_windows: int | None = None) -> tuple[np.ndarray, float]:
    """(windows x samples, fs after decimation) for one record."""
    x, fs = prepare(rec.x, rec.fs, spec.decimate)
    return windows(x, spec.window, spec.hop, max_windows), fs


@dataclass
class WindowPoles:
    ok: bool
    poles: list[Pole]


def identify(win: np.ndarray, fs: float, order: int, method: str = "ls") -> list[WindowPoles]:
    """AR(order) poles (Im z > 0, with covariance) of every window (rows of ``win``), batched.

    ``"ls"``: one call of :func:`service.ident.core.identify_window` (the worker's estimator);
    otherwise :func:`service.ident.batch.ar_fit` and the pole math of :mod:`service.ident.poles`.
    """
    win = np.atleast_2d(win)
    if method == "ls":
        cfg = IdentConfig(order=int(order), track=False, intercept=True)
        est, _ = identify_window(win, fs, config=cfg)
        return [WindowPoles(e.ok, e.poles) for e in est]
    from service.ident import batch
    from service.ident import poles as pm

    fit = batch.ar_fit(win, int(order), method=method)
    z = pm.ar_roots(fit.phi)
    cz = pm.root_covariance(z, fit.phi, fit.cov)
    f, zeta = pm.z_to_fzeta(z, fs)
    cfz = pm.fzeta_covariance(z, cz, fs)
    out = []
    for i in range(win.shape[0]):
        keep = np.flatnonzero(z[i].imag > 0)
        poles = [Pole.model_construct(mode=int(j), harmonic=0, f_hz=float(f[i, j]), zeta=float(zeta[i, j]),
                                      re=float(z[i, j].real), im=float(z[i, j].imag),
                                      f_sd=float(np.sqrt(abs(cfz[i, j, 0, 0]))), zeta_sd=float(np.sqrt(abs(cfz[i, j, 1, 1]))),
                                      cov_z=cz[i, j].tolist(), cov_fz=cfz[i, j].tolist()) for j in keep]
        out.append(WindowPoles(bool(np.all(np.isfinite(fit.phi[i]))), poles))
    return out


def slot_poles(poles: list[Pole], centres_hz: np.ndarray) -> dict[int, Pole] | None:
    """{k: the dominant pole of slot k}; None when the window has no complex pole with a finite
    covariance.

    Slot k is the frequency interval nearer ``centres_hz[k]`` than any other centre (edges half
    way between neighbouring centres). Its dominant pole is the least damped pole inside the
    interval (the sharpest spectral peak there); an empty interval takes the pole nearest the
    centre, so every slot holds a measured pole.
    """
    good = [p for p in poles if np.all(np.isfinite(p.cov_fz)) and np.isfinite(p.f_hz)]
    if not good:
        return None
    c = np.asarray(centres_hz, dtype=float)
    f = np.array([p.f_hz for p in good])
    zeta = np.array([p.zeta for p in good])
    slot = np.argmin(np.abs(f[:, None] - c[None, :]), axis=1)
    out = {}
    for k, ck in enumerate(c):
        inside = np.flatnonzero(slot == k)
        j = inside[np.argmin(zeta[inside])] if inside.size else int(np.argmin(np.abs(f - ck)))
        out[k] = good[j].model_copy(update={"mode": k})
    return out


@dataclass
class WindowFeatures:
    """Features of the windows of one record: x (n, d), cov (n, d, d), and the poles per window."""

    record: str
    label: str
    x: np.ndarray
    cov: np.ndarray
    poles: list[dict[int, Pole]]


def record_features(rec: Record, spec: FeatureSpec, max_windows: int | None = None) -> WindowFeatures:
    """Pole features of every (good) window of ``rec``; windows the identifier rejects are dropped."""
    win, fs = record_windows(rec, spec, max_windows)
    est = identify(win, fs, spec.order, spec.method)
    centres = spec.centres_hz(rec.shaft_hz)
    xs, cs, ps = [], [], []
    for e in est:
        if not e.ok:
            continue
        bp = slot_poles(e.poles, centres) if e.ok else None
        if bp is None:
            continue
        obs = observation(spec.features, bp, None)
        xs.append(obs[0])
        cs.append(obs[1])
        ps.append(bp)
    d = len(spec.features)
    return WindowFeatures(rec.name, rec.label, np.reshape(xs, (-1, d)), np.reshape(cs, (-1, d, d)), ps)


def pole_frequencies(rec: Record, spec: FeatureSpec, max_windows: int | None = None) -> np.ndarray:
    """Natural frequencies [Hz] of all complex poles of all windows of ``rec`` (for learning centres)."""
    win, fs = record_windows(rec, spec, max_windows)
    return np.array([p.f_hz for e in identify(win, fs, spec.order, spec.method) if e.ok for p in e.poles])


def learn_centres(freqs: np.ndarray, n: int, seed: int = 0) -> tuple[float, ...]:
    """``n`` reference frequencies [Hz] from pooled training pole frequencies: sorted 1-D k-means
    centres (deterministic for a given seed)."""
    KMeans = require("sklearn.cluster").KMeans

    freqs = np.asarray(freqs, dtype=float)
    freqs = freqs[np.isfinite(freqs)]
    if freqs.size < n:
        raise ValueError(f"{freqs.size} pole frequencies are too few to learn {n} centres")
    km = KMeans(n_clusters=n, n_init=5, random_state=seed).fit(freqs[:, None])
    # rounded to 0.01 Hz so the recipe written into ReferenceClass.source reads back identical
    return tuple(round(float(c), 2) for c in np.sort(km.cluster_centers_.ravel()))


def with_centres(spec: FeatureSpec, centres: tuple[float, ...]) -> FeatureSpec:
    return replace(spec, centres=tuple(centres))
