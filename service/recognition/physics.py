"""Bearing-fault features of a record: AR poles -> band -> envelope -> defect-line prominences.

Per window (``window`` samples, no overlap): AR(``order``) poles with the worker's estimator
(:func:`service.recognition.features.identify`), the most impulsive pole band, its envelope
spectrum and the soft-limited prominences of the defect families (:mod:`.envelope`), with the
defect frequencies from the bearing geometry and the record's shaft speed (:mod:`.bearing`).

Severity (a number, not a class) per record: the median over windows of the envelope amplitude of
the first line of the family that stands out most, and the median damping ratio of the pole whose
band was analysed (a growing defect rings the band harder and, as it widens, damps it more; a
trend to watch, not a calibrated size).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from service.recognition.bearing import Bearing, parse_bearing
from service.recognition.data import Record, windows
from service.recognition.envelope import FAMILIES, EnvelopeConfig, EnvelopeResult, analyse_window
from service.recognition.features import identify
from service.recognition.model import Labelled

# families a record's severity line is taken from (the sideband and shaft families are evidence,
# not a defect line of their own)
DEFECT_LINES = ("bpfo", "bpfi", "bsf2")


@dataclass(frozen=True)
class BearingRecipe:
    """How a record becomes bearing features; stored with the classes so predict needs nothing else."""

    dataset: str = "cwru"
    channel: str = "de"
    bearing: str = "cwru-de-6205"
    window: int = 8192
    order: int = 12
    q: float = 0.99
    sd_floor_db: float = 1.0
    diagonal: bool = False
    envelope: EnvelopeConfig = field(default_factory=EnvelopeConfig)

    @property
    def features(self) -> list[str]:
        return [f"env_{k}_db" for k in FAMILIES]

    def geometry(self) -> Bearing:
        return parse_bearing(self.bearing)

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, d: dict) -> "BearingRecipe":
        d = dict(d)
        env = EnvelopeConfig(**d.pop("envelope", {}))
        return cls(**d, envelope=env)


@dataclass
class RecordAnalysis:
    """Envelope analysis of every window of a record."""

    record: str
    label: str
    x: np.ndarray                      # (windows, features) soft-limited prominences [dB]
    windows: list[EnvelopeResult]

    def labelled(self) -> Labelled:
        return Labelled(self.record, self.label, self.x)


def analyse_record(rec: Record, recipe: BearingRecipe, max_windows: int | None = None) -> RecordAnalysis:
    """Bearing features of every window of ``rec`` (module doc). Windows the AR fit rejects keep
    the full-band fallback of :func:`.envelope.analyse_window`."""
    x = np.asarray(rec.x, dtype=float) - np.mean(rec.x)
    win = windows(x, recipe.window, None, max_windows)
    est = identify(win, rec.fs, recipe.order)
    defect = recipe.geometry().frequencies(rec.shaft_hz)
    res = []
    for w, e in zip(win, est):
        poles = e.poles if e.ok else []
        f = np.array([p.f_hz for p in poles])
        z = np.array([p.zeta for p in poles])
        res.append(analyse_window(w, rec.fs, defect, f, z, recipe.envelope))
    feats = np.array([r.features(recipe.envelope.cap_db) for r in res]).reshape(-1, len(FAMILIES))
    return RecordAnalysis(rec.name, rec.label, feats, res)


def severity(an: RecordAnalysis) -> dict:
    """Severity of a record (module doc): ``defect`` (family with the largest median prominence),
    ``line`` (median first-line envelope amplitude of that family [signal units^2, g^2 for CWRU]),
    ``prominence_db`` (its median raw prominence), ``zeta`` (median damping of the analysed pole),
    ``band_hz`` (median analysed band centre)."""
    if not an.windows:
        raise ValueError(f"record {an.record}: no window analysed")
    prom = {k: float(np.median([w.prominence_db[k] for w in an.windows])) for k in DEFECT_LINES}
    k = max(prom, key=prom.__getitem__)
    return {"defect": k, "line": float(np.median([w.amplitude[k] for w in an.windows])),
            "prominence_db": prom[k],
            "zeta": float(np.nanmedian([w.pole_zeta for w in an.windows])),
            "band_hz": float(np.median([0.5 * (w.band[0] + w.band[1]) for w in an.windows]))}
