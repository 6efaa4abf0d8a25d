"""Reference classes from labelled pole features, and nearest-class assignment.

Training estimates one Gaussian per class over the window features of :mod:`.features`:

* mean and covariance of the window feature vectors of all records of the class;
* the covariance is shrunk towards its diagonal, in correlation form, with the Ledoit-Wolf
  weight (records of a class are few, 24 for WuHan, so the plain sample covariance over 8-12
  features is noisy), then clipped to be positive definite.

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


def train_classes(data: Sequence[WindowFeatures], spec: FeatureSpec, note: str = "",
                  class_order: Sequence[str] | None = None) -> list[ReferenceClass]:
    """One :class:`ReferenceClass` per label over the windows of ``data`` (all records of a label
    pooled). ``note`` goes into ``source`` after the feature recipe."""
    labels = list(class_order) if class_order else sorted({d.label for d in data})
    out = []
    for lab in labels:
        rows = [d for d in data if d.label == lab]
        if not rows:
            continue
        x = np.concatenate([d.x for d in rows])
        mean, cov = gaussian(x)
        out.append(ReferenceClass(name=lab, features=spec.features, mean=mean.tolist(), cov=cov.tolist(),
                                  n=int(len(x)), source=spec.to_source(note)))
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


def predict_windows(wf: WindowFeatures, classes: Sequence[ReferenceClass]) -> list[str]:
    """Nearest class of every window (the alarm engine's :func:`nearest_class`)."""
    return [nearest_class(x, c, classes).name for x, c in zip(wf.x, wf.cov)]


def predict_record(wf: WindowFeatures, classes: Sequence[ReferenceClass]) -> tuple[str, np.ndarray]:
    """Record-level class: smallest sum of d^2 over the windows; returns (name, sum d^2 per class)."""
    d2 = distances(wf, classes)
    if d2.size == 0:
        raise ValueError(f"record {wf.record}: no window could be identified")
    total = d2.sum(0)
    return classes[int(np.argmin(total))].name, total
