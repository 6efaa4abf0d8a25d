"""Open-set decision: a sample far from every class is ``unknown``, not forced into the nearest.

Each class c carries a calibrated limit L_c on the squared Mahalanobis distance d^2 of its own
members (calibrated by :func:`service.recognition.openset.quantile_limit`). A sample goes to its
nearest class c* = argmin_c d^2_c, and is ``unknown`` when d^2_{c*} > L_{c*}.

The limit travels in ``ReferenceClass.source`` as the token ``d2lim=<value>``
(:func:`source_with_limit`, :func:`limit_of`), so classes stored in the database keep it; a class
without the token has no limit (plain nearest class, as before). The rule lives here, in the
alarm engine's package, because the engine applies it to stored classes (distance rules with
candidate classes); fault recognition (:mod:`service.recognition.openset`) uses the same rule.
"""
from __future__ import annotations

import math
import re
from collections.abc import Mapping

UNKNOWN = "unknown"
_TOKEN = re.compile(r"(?:^|\s)d2lim=([0-9.eE+-]+)(?=\s|$)")


def decide(d2_all: Mapping[str, float], limits: Mapping[str, float | None]) -> tuple[str, str, float]:
    """(decision, nearest class, its d^2): decision is the nearest class, or :data:`UNKNOWN` when
    its d^2 exceeds the class's limit (a missing or None limit never says unknown)."""
    if not d2_all:
        raise ValueError("decide needs the distance to at least one class")
    best = min(d2_all, key=d2_all.__getitem__)
    d2 = float(d2_all[best])
    lim = limits.get(best)
    if lim is not None and (not math.isfinite(d2) or d2 > lim):
        return UNKNOWN, best, d2
    return best, best, d2


def limit_of(source: str) -> float | None:
    """The ``d2lim=`` value in a class's source text, or None."""
    m = _TOKEN.search(source or "")
    return float(m.group(1)) if m else None


def source_with_limit(source: str, limit: float) -> str:
    """``source`` with its ``d2lim=`` token set to ``limit`` (replacing an old one)."""
    base = _TOKEN.sub(" ", source or "").strip()
    return f"{base} d2lim={limit:.6g}".strip()


def open_set_name(d2_all: Mapping[str, float], sources: Mapping[str, str]) -> str:
    """Name for the alarm engine: the nearest class by ``d2_all``, or :data:`UNKNOWN` when beyond
    the limit in its source (see :func:`decide`)."""
    return decide(d2_all, {k: limit_of(s) for k, s in sources.items()})[0]
