"""Reference classes from labelled pole features, and nearest-class assignment.

Training estimates one Gaussian per class over the window features of :mod:`.features`:

* mean and covariance of the window feature vectors of all records of the class;
* the covariance is shrunk towards its diagonal, in correlation form, with the Ledoit-Wolf
  weight (records of a class are few, 24 for WuHan, so the plain sample covariance over 8-12
  features is noisy), then clipped to be positive definite.

Open set: each class's ``source`` ends with ``d2lim=<L>``, the ``q`` quantile of the d^2 of its
training windows measured out of record (against the class re-estimated without the window's
record; in sample when the class has one record), see :mod:`.openset`. The alarm engine reads the
same token (``service.alarms.rules`` calls :func:`service.alarms.openset.open_set_name`).

Classification is exactly the alarm engine's: :func:`service.alarms.classes.nearest_class`,
d^2 = (x - m)^T (C_class + C_obs)^-1 (x - m), smallest d^2 wins. A record is assigned by summing
d^2 over its windows (independent windows: the joint log-likelihood up to constants) — reported
next to the per-window decision.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from schemas.classes import ReferenceClass
from schemas.optional import require
from service.alarms.classes import mahalanobis2, nearest_class
from service.recognition.features import FeatureSpec, WindowFeatures
from service.recognition.openset import (
    UNKNOWN,
    limit_of,
    quantile_limit,
    source_with_limit,
)


def gaussian(x: np.ndarray, shrink: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Mean (d,) and covariance (d, d) of the rows of ``x``.

    With ``shrink`` the correlation matrix R becomes (1 - a) R + a I with the Ledoit-Wolf weight a
    (sklearn's estimate on the standardised rows); the variances are kept. Eigenvalues of R are
    floored at 1e-6 of the largest so the result is positive definite.
    """
    ledoit_wolf_shrinkage = require("sklearn.covariance").ledoit_wolf_shrinkage

    x = np.asarray(x, dtype=float)
    n, d = x.shape
    if n < 2:
        raise ValueError(f"a class needs at least 2 windows, got {n}")
    if not np.all(np.isfinite(x)):
        raise ValueError("features contain NaN or inf")
    mean = x.mean(0)
    sd = x.std(0, ddof=1)
    sd = np.where(sd > 0, sd, 1e-12 * (np.abs(mean) + 1.0))
    z = (x - mean) / sd
    r = (z.T @ z) / (n - 1)
    if shrink and n >= 3:
        a = float(ledoit_wolf_shrinkage(z, assume_centered=True))
        r = (1 - a) * r + a * np.eye(d)
    w, v = np.linalg.eigh(0.5 * (r + r.T))
    w = np.clip(w, 1e-6 * max(w.max(), 1e-300), None)
    cov = ((v * w) @ v.T) * np.outer(sd, sd)
    return mean, 0.5 * (cov + cov.T)


def _d2(x: np.ndarray, cov_obs: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
    cls = ReferenceClass(name="tmp", features=[f"f_hz@{i}" for i in range(len(mean))], mean=mean.tolist(),
                         cov=cov.tolist(), n=2)
    return np.array([mahalanobis2(xi, ci, cls) for xi, ci in zip(x, cov_obs)])


def train_classes(data: Sequence[WindowFeatures], spec: FeatureSpec, note: str = "",
                  class_order: Sequence[str] | None = None, q: float = 0.99) -> list[ReferenceClass]:
    """One :class:`ReferenceClass` per label over the windows of ``data`` (all records of a label
    pooled), with its open-set limit in ``source`` (module doc). ``note`` goes into ``source``
    after the feature recipe (dropped if recipe, note and limit do not fit in 256 characters)."""
    labels = list(class_order) if class_order else sorted({d.label for d in data})
    out = []
    for lab in labels:
        rows = [d for d in data if d.label == lab and len(d.x)]
        if not rows:
            continue
        x = np.concatenate([d.x for d in rows])
        mean, cov = gaussian(x)
        if len(rows) >= 2:
            d2 = np.concatenate([_d2(r.x, r.cov, *gaussian(np.concatenate([o.x for o in rows if o is not r])))
                                 for r in rows])
        else:
            d2 = _d2(x, np.concatenate([d.cov for d in rows]), mean, cov)
        lim = max(quantile_limit(d2, q), 1e-9)
        src = source_with_limit(spec.to_source(note), lim)
        if len(src) > 256:
            src = source_with_limit(spec.to_source(), lim)
        out.append(ReferenceClass(name=lab, features=spec.features, mean=mean.tolist(), cov=cov.tolist(),
                                  n=int(len(x)), source=src))
    if len(out) < 2:
        raise ValueError(f"need windows of at least two classes to train, got {[c.name for c in out]}")
    return out


def spec_of(classes: Sequence[ReferenceClass]) -> FeatureSpec:
    """The feature recipe the classes were trained with (all classes must agree)."""
    specs = {FeatureSpec.from_source(c.source) for c in classes}
    if len(specs) != 1:
        raise ValueError("the classes were trained with different feature recipes")
    spec = specs.pop()
    if spec.features != list(classes[0].features):
        raise ValueError("class features do not match the recipe in their source")
    return spec


def distances(wf: WindowFeatures, classes: Sequence[ReferenceClass]) -> np.ndarray:
    """d^2 (windows x classes) with the alarm engine's :func:`mahalanobis2`."""
    return np.array([[mahalanobis2(x, c, cls) for cls in classes] for x, c in zip(wf.x, wf.cov)]).reshape(-1, len(classes))


def predict_windows(wf: WindowFeatures, classes: Sequence[ReferenceClass], open_set: bool = False) -> list[str]:
    """Nearest class of every window (the alarm engine's :func:`nearest_class`); with ``open_set``
    ``unknown`` beyond the class's limit."""
    out = []
    for x, c in zip(wf.x, wf.cov):
        a = nearest_class(x, c, classes)
        lim = limit_of(next(k.source for k in classes if k.name == a.name)) if open_set else None
        out.append(UNKNOWN if lim is not None and a.d2 > lim else a.name)
    return out


def predict_record(wf: WindowFeatures, classes: Sequence[ReferenceClass], open_set: bool = False
                   ) -> tuple[str, np.ndarray, float]:
    """Record-level class: smallest sum of d^2 over the windows; with ``open_set`` ``unknown`` when
    the median window d^2 to it exceeds its limit. Returns (name, sum d^2 per class, median d^2
    to the nearest class)."""
    d2 = distances(wf, classes)
    if d2.size == 0:
        raise ValueError(f"record {wf.record}: no window could be identified")
    total = d2.sum(0)
    k = int(np.argmin(total))
    med = float(np.median(d2[:, k]))
    lim = limit_of(classes[k].source) if open_set else None
    return (UNKNOWN if lim is not None and med > lim else classes[k].name), total, med
