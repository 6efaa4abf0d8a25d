"""Gaussian classes over any named feature vector, with a calibrated open-set limit.

A class is the mean m and covariance C of its training windows (C from
:func:`service.recognition.classifier.gaussian`: Ledoit-Wolf shrunk correlation, variances kept,
plus an optional variance floor ``sd_floor`` per feature, the resolution below which two windows
are not told apart). Distance of a window x:

    d^2 = (x - m)^T C^-1 (x - m)

Record decision: the class with the smallest summed d^2 over the record's windows; the record's
distance is the median window d^2 to that class; ``unknown`` when it exceeds the class limit
(:mod:`.openset`). Window decision: nearest class, ``unknown`` beyond the limit.

Defect-line consistency (optional, ``line_level``): some features are evidence of a defect line
(the bearing recogniser's BPFO, BPFI, 2 BSF prominences). A class records which of them stand out
in it (median over its windows above ``line_level``); a record (median over its windows) or a
window whose standing-out lines are not exactly the nearest class's is ``unknown`` too: a record
whose outer-race lines stand out is not a member of a class in which they never did, however near
it is in d^2. With ``lines_decide``, a class whose lines stand out is judged by them alone (the
lines do not depend on the defect's size, the d^2 over the other features does); the d^2 limit
then guards only the classes without a standing-out line (normal, and on CWRU ball).

The limit L_c is calibrated out of record: with R >= 2 training records in the class, the windows
of each record are measured against the class re-estimated from the other records, and L_c is the
``q`` quantile of those d^2 (with one record, its two halves in time stand in for two records;
said in ``calibration``).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from service.recognition.classifier import gaussian
from service.recognition.openset import UNKNOWN, decide, quantile_limit


class RecognitionClass(BaseModel):
    """One class of a recognition model (JSON exchange format)."""

    model_config = ConfigDict(extra="forbid")

    name: str = Field(min_length=1, max_length=128)
    features: list[str] = Field(min_length=1)
    mean: list[float]
    cov: list[list[float]]
    n: int = Field(ge=2, description="training windows")
    records: int = Field(ge=1, description="training records")
    d2_limit: float = Field(gt=0, description="calibrated open-set limit on d^2")
    calibration: str = Field("", description="how d2_limit was calibrated")
    line_features: list[str] = Field(default_factory=list, description="features that are defect-line evidence")
    line_level: float | None = Field(None, description="level above which a line feature stands out")
    lines: list[str] = Field(default_factory=list, description="line features that stand out in this class")
    lines_decide: bool = Field(False, description="with standing-out lines, they alone decide membership "
                                                  "(the d^2 limit then does not apply)")

    def beyond(self, d2: float, x: np.ndarray) -> bool:
        """Whether a sample at ``d2`` with (median) features ``x`` is outside this class."""
        if not self.lines_match(x):
            return True
        if self.lines_decide and self.lines:
            return False
        return d2 > self.d2_limit

    def line_set(self, x: np.ndarray) -> set[str]:
        """The line features of ``x`` (one vector) above ``line_level``."""
        if self.line_level is None:
            return set(self.lines)
        idx = [self.features.index(f) for f in self.line_features]
        return {f for f, i in zip(self.line_features, idx) if x[i] > self.line_level}

    def lines_match(self, x: np.ndarray) -> bool:
        """Whether the lines standing out in ``x`` are this class's (always True without a level)."""
        return self.line_level is None or self.line_set(x) == set(self.lines)


@dataclass
class Labelled:
    """Feature windows of one record: x (windows, d)."""

    record: str
    label: str
    x: np.ndarray


def _fit(x: np.ndarray, sd_floor: np.ndarray | None, diagonal: bool = False) -> tuple[np.ndarray, np.ndarray]:
    mean, cov = gaussian(x)
    if diagonal:
        cov = np.diag(np.diag(cov))
    if sd_floor is not None:
        cov = cov + np.diag(np.square(sd_floor))
    return mean, cov


def d2_to(x: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """d^2 of every row of ``x`` from (mean, cov)."""
    d = np.atleast_2d(x) - mean
    return np.einsum("ij,jk,ik->i", d, np.linalg.pinv(cov, hermitian=True), d)


def train(data: Sequence[Labelled], features: Sequence[str], *, q: float = 0.99,
          sd_floor: Sequence[float] | None = None, class_order: Sequence[str] | None = None,
          diagonal: bool = False, line_features: Sequence[str] = (), line_level: float | None = None,
          lines_decide: bool = False) -> list[RecognitionClass]:
    """One class per label of ``data`` with its out-of-record open-set limit (module doc); with
    ``line_level``, each class also records which ``line_features`` stand out in it (median over
    its windows above the level)."""
    floor = None if sd_floor is None else np.asarray(sd_floor, dtype=float)
    labels = list(class_order) if class_order else sorted({d.label for d in data})
    out = []
    for lab in labels:
        recs = [d for d in data if d.label == lab and len(d.x)]
        if not recs:
            continue
        x = np.concatenate([d.x for d in recs])
        mean, cov = _fit(x, floor, diagonal)
        parts = [r.x for r in recs]
        how = f"q{q:g} of out-of-record d2 over {len(recs)} records"
        if len(recs) == 1 and len(x) >= 6:
            # one record: its two halves in time stand in for records (still one recording)
            parts = [x[: len(x) // 2], x[len(x) // 2:]]
            how = f"q{q:g} of out-of-half d2 (one record cut in two halves in time)"
        if len(parts) >= 2:
            d2 = np.concatenate([d2_to(p, *_fit(np.concatenate([o for j, o in enumerate(parts) if j != i]), floor,
                                                diagonal)) for i, p in enumerate(parts)])
        else:
            d2 = d2_to(x, mean, cov)
            how = f"q{q:g} of in-sample d2 (one short record)"
        med = np.median(x, axis=0)
        lines = [] if line_level is None else [f for f in line_features if med[list(features).index(f)] > line_level]
        out.append(RecognitionClass(name=lab, features=list(features), mean=mean.tolist(), cov=cov.tolist(),
                                    n=len(x), records=len(recs), d2_limit=max(quantile_limit(d2, q), 1e-9),
                                    line_features=list(line_features), line_level=line_level, lines=lines,
                                    lines_decide=lines_decide,
                                    calibration=how))
    if len(out) < 2:
        raise ValueError(f"need windows of at least two classes to train, got {[c.name for c in out]}")
    return out


def distances(x: np.ndarray, classes: Sequence[RecognitionClass]) -> np.ndarray:
    """d^2 (windows x classes)."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    return np.column_stack([d2_to(x, np.asarray(c.mean), np.asarray(c.cov)) for c in classes])


def predict_windows(x: np.ndarray, classes: Sequence[RecognitionClass], open_set: bool = True,
                    lines: bool = True) -> list[str]:
    """Nearest class of every window, ``unknown`` beyond its limit when ``open_set``."""
    d2 = distances(x, classes)
    out = []
    for xi, row in zip(np.atleast_2d(x), d2):
        c = classes[int(np.argmin(row))]
        if not open_set:
            out.append(c.name)
        elif lines:
            out.append(UNKNOWN if c.beyond(float(row.min()), xi) else c.name)
        else:
            out.append(decide(dict(zip((k.name for k in classes), row)), {c.name: c.d2_limit})[0])
    return out


@dataclass
class RecordDecision:
    predicted: str        # class or "unknown"
    nearest: str          # nearest class even when unknown
    d2: float             # median window d^2 to the nearest class
    d2_limit: float
    d2_mean: dict[str, float]


def predict_record(x: np.ndarray, classes: Sequence[RecognitionClass], open_set: bool = True) -> RecordDecision:
    """Record decision (module doc): smallest summed d^2, median window d^2 against the limit."""
    d2 = distances(x, classes)
    if d2.size == 0:
        raise ValueError("no window to classify")
    k = int(np.argmin(d2.sum(0)))
    c = classes[k]
    med = float(np.median(d2[:, k]))
    name = UNKNOWN if (open_set and c.beyond(med, np.median(np.atleast_2d(x), axis=0))) else c.name
    return RecordDecision(name, c.name, med, c.d2_limit, {cl.name: float(v) for cl, v in zip(classes, d2.mean(0))})
