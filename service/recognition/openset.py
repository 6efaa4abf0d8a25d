"""Open-set decision: a sample far from every class is ``unknown``, not forced into the nearest.

Each class c carries a calibrated limit L_c on the squared Mahalanobis distance d^2 of its own
members: the ``q`` quantile of d^2 of the class's training samples measured *out of record*
(each record's windows against the class re-estimated without that record), so that L_c is what
an unseen record of the class really scores, not the optimistic in-sample value. A sample goes to
its nearest class c* = argmin_c d^2_c, and is ``unknown`` when d^2_{c*} > L_{c*}.

The same rule serves the alarm engine (``service.alarms.rules``, distance rules with candidate
classes), so the decision itself (:func:`decide`, :func:`open_set_name`) and the ``d2lim=<value>``
token that carries the limit in ``ReferenceClass.source`` (:func:`source_with_limit`,
:func:`limit_of`) live in :mod:`service.alarms.openset` (the alarm engine imports only the store
and schemas) and are re-exported here; the calibration of the limit is this module's own.
"""
from __future__ import annotations

import numpy as np

from service.alarms.openset import UNKNOWN, decide, limit_of, open_set_name, source_with_limit

__all__ = ["UNKNOWN", "decide", "limit_of", "open_set_name", "quantile_limit", "source_with_limit"]


def quantile_limit(d2: np.ndarray, q: float = 0.99) -> float:
    """The ``q`` quantile of the finite values of ``d2`` (linear interpolation); ValueError when
    there are none or ``q`` is outside (0, 1]."""
    d2 = np.asarray(d2, dtype=float)
    d2 = d2[np.isfinite(d2)]
    if d2.size == 0:
        raise ValueError("no finite distances to calibrate a limit from")
    if not 0 < q <= 1:
        raise ValueError(f"quantile must be in (0, 1], got {q}")
    return float(np.quantile(d2, q))
