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
from service.recognition.envelope import (
    FAMILIES,
    EnvelopeConfig,
    EnvelopeResult,
    analyse_window,
)
from service.recognition.features import identify
from service.recognition.model import Labelled

# families a record's severity line is taken from (the sideband and shaft families are evidence,
# not a defect line of their own)
DEFECT_LINES = ("bpfo", "bpfi", "bsf2")


@dataclass(frozen=True)
class BearingRecipe:
    """How a record becomes bearing features; stored with the classes so predict needs nothing else.

    bearing: catalog name or geometry text (:func:`.bearing.parse_bearing`); window: samples per
    window; order: AR order of the pole fit; q: open-set quantile; sd_floor_db: per-feature
    standard-deviation floor of the classes [dB]; diagonal: diagonal class covariances (chosen on
    the fan-end development channel, docs/recognition.md); mode: ``"prominence"`` (the six
    soft-limited prominences) or ``"relative"`` (each minus the window's median, plus the median;
    tried, not the default); line_db: a defect line (BPFO, BPFI, 2 BSF) "stands out" when its raw
    prominence exceeds this [dB]; a record whose standing-out lines are not its nearest class's is
    ``unknown`` (:mod:`.model`; 15 dB chosen on the fan-end development channel; None = off);
    lines_decide: a class with standing-out lines is judged by them alone, no d^2 limit (:mod:`.model`).
    """

    dataset: str = "cwru"
    channel: str = "de"
    bearing: str = "cwru-de-6205"
    window: int = 8192
    order: int = 12
    q: float = 0.99
    sd_floor_db: float = 1.0
    diagonal: bool = True
    mode: str = "prominence"
    line_db: float | None = 15.0
    lines_decide: bool = True
    envelope: EnvelopeConfig = field(default_factory=EnvelopeConfig)

    @property
    def line_features(self) -> list[str]:
        """The features that are defect-line evidence (checked against ``line_db``)."""
        return [f"env_{k}_db" for k in DEFECT_LINES] if self.mode == "prominence" else []

    @property
    def line_level(self) -> float | None:
        """``line_db`` in feature units (the soft limit c tanh(P / c) of the envelope config)."""
        if self.line_db is None or self.mode != "prominence":
            return None
        c = self.envelope.cap_db
        return float(c * np.tanh(self.line_db / c))

    @property
    def features(self) -> list[str]:
        names = [f"env_{k}_db" for k in FAMILIES]
        return names if self.mode == "prominence" else [f"{n}_rel" for n in names] + ["env_median_db"]

    def geometry(self) -> Bearing:
        return parse_bearing(self.bearing)

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, d: dict) -> BearingRecipe:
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
    if recipe.mode not in ("prominence", "relative"):
        raise ValueError(f"recipe mode must be 'prominence' or 'relative', got {recipe.mode!r}")
    if recipe.mode == "relative":
        med = np.median(feats, axis=1, keepdims=True)
        feats = np.hstack([feats - med, med])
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


FORMAT = "polewatch-recognition/2"


@dataclass
class BearingModel:
    """A trained bearing recogniser: the recipe and its classes (JSON file, :func:`save` / :func:`load`)."""

    recipe: BearingRecipe
    classes: list  # list[model.RecognitionClass]
    note: str = ""

    def to_json(self) -> dict:
        return {"format": FORMAT, "dataset": self.recipe.dataset, "note": self.note,
                "recipe": self.recipe.to_json(), "classes": [c.model_dump() for c in self.classes]}

    @classmethod
    def from_json(cls, d: dict) -> BearingModel:
        from service.recognition.model import RecognitionClass

        if not isinstance(d, dict) or d.get("format") != FORMAT:
            raise ValueError(f"not a {FORMAT} model file")
        try:
            recipe = BearingRecipe.from_json(d["recipe"])
            classes = [RecognitionClass.model_validate(c) for c in d["classes"]]
        except (KeyError, TypeError) as exc:
            raise ValueError(f"{FORMAT} model file lacks {exc}") from None
        if any(c.features != recipe.features for c in classes):
            raise ValueError("class features do not match the recipe")
        return cls(recipe, classes, str(d.get("note", "")))


def train_bearing(records, recipe: BearingRecipe = BearingRecipe(), max_windows: int | None = None,
                  note: str = "") -> BearingModel:
    """Classes (one per label) over the bearing features of labelled ``records``."""
    from service.recognition import model

    if not records:
        raise ValueError("no training records")
    unlabelled = [r.name for r in records if r.label in ("", "unknown")]
    if unlabelled:
        raise ValueError(f"training records without a label: {unlabelled[:5]}")
    data = [analyse_record(r, recipe, max_windows).labelled() for r in records]
    classes = model.train(data, recipe.features, q=recipe.q, sd_floor=[recipe.sd_floor_db] * len(recipe.features),
                          diagonal=recipe.diagonal, line_features=recipe.line_features, line_level=recipe.line_level,
                          lines_decide=recipe.lines_decide)
    return BearingModel(recipe, classes, note)


def predict_bearing(rec: Record, bm: BearingModel, max_windows: int | None = None) -> dict:
    """One record's result: ``predicted`` (class or ``unknown``), ``nearest``, ``distance`` (sqrt of
    the median window d^2 to the nearest class) and ``limit`` (sqrt of its open-set limit), in
    sigma; ``severity`` (:func:`severity`); ``windows``, ``votes`` (per-window decisions) and
    ``d2_mean`` per class; plus the per-window decisions under ``window_classes``."""
    from collections import Counter

    from service.recognition import model

    an = analyse_record(rec, bm.recipe, max_windows)
    if len(an.x) == 0:
        raise ValueError(f"record {rec.name}: no window could be analysed")
    dec = model.predict_record(an.x, bm.classes)
    wins = model.predict_windows(an.x, bm.classes)
    return {"record": rec.name, "label": rec.label, "predicted": dec.predicted, "nearest": dec.nearest,
            "distance": round(float(np.sqrt(dec.d2)), 3), "limit": round(float(np.sqrt(dec.d2_limit)), 3),
            "severity": {k: (round(v, 6) if isinstance(v, float) else v) for k, v in severity(an).items()},
            "windows": len(wins), "votes": dict(Counter(wins)),
            "d2_mean": {k: round(v, 3) for k, v in dec.d2_mean.items()}, "window_classes": wins}
