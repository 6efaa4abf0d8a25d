"""Reference classes: Mahalanobis distance, nearest-class assignment, learning by Gaussian mixture.

    d^2 = (x - m)^T (C_class + C_obs)^-1 (x - m)

x: observed feature vector, C_obs its covariance (from the pole covariance), (m, C_class) the class.
Adding C_obs makes a poorly identified pole (large covariance) count as close to every class
rather than far from all of them: uncertainty never raises an alarm on its own.
"""
from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from schemas.classes import ClassAssignment, ReferenceClass, parse_feature
from schemas.optional import require
from schemas.poles import Pole

# (field) -> (covariance block, index inside it)
_COV_INDEX = {"f_hz": ("fz", 0), "zeta": ("fz", 1), "re": ("z", 0), "im": ("z", 1)}


def mahalanobis2(x: Sequence[float], cov_obs: np.ndarray | None, cls: ReferenceClass) -> float:
    """Squared Mahalanobis distance of ``x`` (covariance ``cov_obs``, None = exact) from ``cls``.

    d^2 = (x - m)^T (C_class + C_obs)^-1 (x - m); a singular sum is handled by the pseudo-inverse
    (directions with zero variance then do not count), so the result is always finite.
    """
    x = np.asarray(x, dtype=float)
    mean = np.asarray(cls.mean, dtype=float)
    if x.shape != mean.shape:
        raise ValueError(f"observation has {x.size} features, class {cls.name!r} has {mean.size}")
    c = np.asarray(cls.cov, dtype=float)
    if cov_obs is not None:
        c = c + np.asarray(cov_obs, dtype=float)
    d = x - mean
    return float(d @ np.linalg.pinv(c, hermitian=True) @ d)


def nearest_class(x: Sequence[float], cov_obs: np.ndarray | None, classes: Sequence[ReferenceClass]) -> ClassAssignment:
    """The class with the smallest d^2 (fault isolation by name); all classes share ``features``."""
    if not classes:
        raise ValueError("nearest_class needs at least one class")
    feats = classes[0].features
    for c in classes[1:]:
        if c.features != feats:
            raise ValueError(f"classes {classes[0].name!r} and {c.name!r} use different features")
    d2 = {c.name: mahalanobis2(x, cov_obs, c) for c in classes}
    best = min(d2, key=d2.__getitem__)
    return ClassAssignment(name=best, d2=d2[best], d2_all=d2)


def observation(features: Sequence[str], poles: Mapping[int, Pole], mode: int | None) -> tuple[np.ndarray, np.ndarray] | None:
    """Feature vector and its covariance from the poles of one frame ({mode: pole}).

    Plain names take the pole of ``mode``; ``field@k`` the pole of mode k. Covariances come from
    the pole's cov_fz (f, zeta) and cov_z (re, im); cross terms between blocks or modes, which the
    identifier does not provide, are zero. None if a needed pole is missing.
    """
    n = len(features)
    x = np.empty(n)
    cov = np.zeros((n, n))
    where: list[tuple[int, str, int]] = []
    for i, name in enumerate(features):
        field, k = parse_feature(name)
        k = mode if k is None else k
        if k is None or k not in poles:
            return None
        p = poles[k]
        x[i] = getattr(p, field)
        block, j = _COV_INDEX[field]
        where.append((k, block, j))
    for i, (ki, bi, ji) in enumerate(where):
        for j, (kj, bj, jj) in enumerate(where):
            if ki == kj and bi == bj:
                src = poles[ki].cov_fz if bi == "fz" else poles[ki].cov_z
                cov[i, j] = src[ji][jj]
    return x, cov


def learn_classes(
    x: np.ndarray, features: Sequence[str], *, n_components: int = 1, names: Sequence[str] | None = None,
    prefix: str = "class", source: str = "", random_state: int = 0,
) -> list[ReferenceClass]:
    """Fit a Gaussian mixture (full covariances) to rows of ``x`` and return one class per component.

    Components are ordered by their weight (largest first), so with ``names=["healthy", ...]`` the
    dominant cluster gets the first name. ``n`` is the number of rows assigned to each component.
    """
    GaussianMixture = require("sklearn.mixture").GaussianMixture

    x = np.asarray(x, dtype=float)
    if x.ndim != 2 or x.shape[1] != len(features):
        raise ValueError(f"x must be (n, {len(features)}) for features {list(features)}, got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("x contains NaN or inf")
    if names is not None and len(names) != n_components:
        raise ValueError(f"{len(names)} names for {n_components} components")
    if x.shape[0] < max(2, n_components * (len(features) + 1)):
        raise ValueError(f"{x.shape[0]} observations are too few for {n_components} component(s) "
                         f"over {len(features)} features")
    gm = GaussianMixture(n_components=n_components, covariance_type="full", reg_covar=1e-12 * float(np.var(x)) + 1e-30,
                         n_init=3, random_state=random_state).fit(x)
    labels = gm.predict(x)
    order = np.argsort(-gm.weights_, kind="stable")
    out = []
    for rank, k in enumerate(order):
        cov = gm.covariances_[k]
        cov = 0.5 * (cov + cov.T)
        name = names[rank] if names is not None else f"{prefix}{rank}"
        out.append(ReferenceClass(name=name, features=list(features), mean=gm.means_[k].tolist(), cov=cov.tolist(),
                                  n=max(1, int(np.sum(labels == k))), source=source))
    return out


def load_classes(path: str | Path) -> list[ReferenceClass]:
    """Read classes.json (a JSON list of ReferenceClass objects)."""
    data = json.loads(Path(path).read_text())
    if not isinstance(data, list):
        raise ValueError(f"{path}: expected a JSON list of reference classes")
    return [ReferenceClass.model_validate(d) for d in data]


def dump_classes(classes: Sequence[ReferenceClass], path: str | Path) -> None:
    Path(path).write_text(json.dumps([c.model_dump() for c in classes], indent=1))
