"""Train reference classes from labelled records, and classify records with them.

The per-data-set recipes (:data:`DEFAULT_SPECS`) were fixed as follows, and are not tuned per fold:

* ``cwru``: drive-end channel, windows of 2048 samples (0.17 s, ~5 shaft turns at 12 kHz), AR(12),
  six slot centres learned from the training windows' poles (k-means, Hz).
* ``wuhan``: the whole 1024-sample record decimated by 4 (fs 512 Hz, 256 samples), AR(8),
  slot centres 1X, 2X, 3X, 4X of the shaft frequency.

The sensitivity of the result to these choices is measured by ``bench/measured.py`` (order sweep)
and reported in docs/recognition.md.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from schemas.classes import ReferenceClass
from service.recognition import classifier
from service.recognition.data import Record
from service.recognition.features import (
    FeatureSpec,
    WindowFeatures,
    learn_centres,
    pole_frequencies,
    record_features,
)
from service.recognition.openset import limit_of

DEFAULT_SPECS: dict[str, FeatureSpec] = {
    # centres are placeholders until learned from the training data (learn_centres)
    "cwru": FeatureSpec(dataset="cwru", channel="de", order=12, window=2048, centres=(1.0,), unit="hz"),
    "wuhan": FeatureSpec(dataset="wuhan", channel="x", order=8, window=256, decimate=4,
                         centres=(1.0, 2.0, 3.0, 4.0), unit="x"),
}
LEARN_CENTRES = {"cwru": True, "wuhan": False}


def default_spec(dataset: str, order: int | None = None) -> FeatureSpec:
    if dataset not in DEFAULT_SPECS:
        raise ValueError(f"unknown data set {dataset!r}; known: {sorted(DEFAULT_SPECS)}")
    spec = DEFAULT_SPECS[dataset]
    return replace(spec, order=int(order)) if order else spec


def fit_spec(records: Sequence[Record], spec: FeatureSpec, max_windows: int | None = None) -> FeatureSpec:
    """The spec with slot centres learned from ``records`` when the data set learns them
    (one centre per pole pair of the AR order), else ``spec`` unchanged."""
    if not LEARN_CENTRES.get(spec.dataset, False):
        return spec
    freqs = np.concatenate([pole_frequencies(r, spec, max_windows) for r in records])
    return replace(spec, centres=learn_centres(freqs, spec.order // 2))


def featurize(records: Sequence[Record], spec: FeatureSpec, max_windows: int | None = None) -> list[WindowFeatures]:
    return [record_features(r, spec, max_windows) for r in records]


def train(records: Sequence[Record], dataset: str, *, order: int | None = None, max_windows: int | None = None,
          note: str = "") -> tuple[list[ReferenceClass], list[WindowFeatures]]:
    """Reference classes (one per label) from labelled ``records``; also returns their features."""
    if not records:
        raise ValueError("no training records")
    unknown = [r.name for r in records if r.label in ("", "unknown")]
    if unknown:
        raise ValueError(f"training records without a label: {unknown[:5]}")
    spec = fit_spec(records, default_spec(dataset, order), max_windows)
    feats = featurize(records, spec, max_windows)
    return classifier.train_classes(feats, spec, note=note), feats


@dataclass
class RecordResult:
    record: str
    label: str
    predicted: str            # nearest class, or "unknown" beyond its open-set limit
    windows: int
    votes: dict[str, int]
    d2_mean: dict[str, float]
    nearest: str = ""
    distance: float = 0.0     # sqrt of the median window d^2 to the nearest class [sigma]
    limit: float | None = None
    severity: dict = field(default_factory=dict)


def classify(records: Sequence[Record], classes: Sequence[ReferenceClass], max_windows: int | None = None
             ) -> tuple[list[RecordResult], list[WindowFeatures], list[list[str]]]:
    """Classify every record with ``classes`` (recipe read from the classes' ``source``).

    Returns per-record results (class = smallest summed d^2 over its windows), the window features
    and the per-window nearest classes.
    """
    spec = classifier.spec_of(classes)
    out, feats, per_window = [], [], []
    for rec in records:
        wf = record_features(rec, spec, max_windows)
        if len(wf.x) == 0:
            raise ValueError(f"record {rec.name}: no window could be identified")
        wins = classifier.predict_windows(wf, classes, open_set=True)
        name, total, med = classifier.predict_record(wf, classes, open_set=True)
        nearest = classes[int(np.argmin(total))]
        votes = {k: wins.count(k) for k in dict.fromkeys([c.name for c in classes] + wins)}
        lim = limit_of(nearest.source)
        # severity of a pole pattern: the damping of its least damped slot pole (median over windows)
        zeta = float(np.median([min(p.zeta for p in bp.values()) for bp in wf.poles]))
        out.append(RecordResult(rec.name, rec.label, name, len(wins), votes,
                                {c.name: float(t / len(wins)) for c, t in zip(classes, total)}, nearest.name,
                                float(np.sqrt(med)), None if lim is None else float(np.sqrt(lim)),
                                {"zeta": zeta}))
        feats.append(wf)
        per_window.append(wins)
    return out, feats, per_window
