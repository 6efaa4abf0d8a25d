"""Pole tracking: stable mode ids across windows of one channel, and the harmonic flag.

Each new window's poles are assigned to the channel's live tracks by the Hungarian algorithm
(``scipy.optimize.linear_sum_assignment``) on the squared Mahalanobis distance in the (f, zeta)
plane, with the covariance of the difference ``C_track + C_new + Q`` (``Q``: how far a mode may move
between windows, a random walk of ``q_f * f`` [Hz] and ``q_zeta`` [-]). Pairs beyond the gate
(chi-square, 2 dof, 99.9 %: 13.8) are not matched: the pole opens a new track with a fresh id.
A track not seen for ``max_missed`` windows is dropped.

Harmonic flag: a pole within ``tol * k * f_rot`` (and within its own sigma band) of ``k x`` the
running speed ``f_rot`` is a candidate harmonic ``k``; it is flagged when its track was also at
``k x`` speed in the previous window where it was seen (locked to the speed), or when it is new.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from scipy.optimize import linear_sum_assignment

__all__ = ["ModeTracker", "harmonic_order", "assign"]

GATE_D2 = 13.8155  # chi2.ppf(0.999, 2)


def harmonic_order(f_hz: float, f_sd: float, f_rot: float, tol: float = 0.02, sigma: float = 3.0,
                   k_max: int = 8) -> int:
    """k in 1..k_max when ``|f - k f_rot| <= max(tol k f_rot, min(sigma f_sd, 2 tol k f_rot))``
    (the sigma band counts, but never widens the test past twice the relative band), else 0.
    f_rot [Hz]; nan -> 0."""
    if not (math.isfinite(f_rot) and f_rot > 0 and math.isfinite(f_hz)):
        return 0
    k = int(round(f_hz / f_rot))
    if not 1 <= k <= k_max:
        return 0
    band = tol * k * f_rot
    sd_band = min(sigma * f_sd, 2 * band) if math.isfinite(f_sd) else 0.0
    return k if abs(f_hz - k * f_rot) <= max(band, sd_band) else 0


def _d2(x1, c1, x2, c2, q):
    """Squared Mahalanobis distance of two (f, zeta) points with covariance c1 + c2 + q (2x2 as
    nested lists/tuples); inf when that covariance is not positive definite."""
    a = c1[0][0] + c2[0][0] + q[0]
    b = c1[0][1] + c2[0][1]
    c = c1[1][1] + c2[1][1] + q[1]
    det = a * c - b * b
    if not det > 0:
        return math.inf
    d0, d1 = x2[0] - x1[0], x2[1] - x1[1]
    r = (c * d0 * d0 - 2 * b * d0 * d1 + a * d1 * d1) / det
    return r if math.isfinite(r) else math.inf


def assign(prev_x, prev_c, new_x, new_c, gate: float = GATE_D2, q=None) -> list[tuple[int, int]]:
    """Hungarian assignment of new points ``(m, 2)`` to previous ``(n, 2)`` with 2x2 covariances
    (the distance uses their sum plus ``q[i] = (var_f, var_zeta)`` of track i); returns matched
    (prev index, new index) pairs with d^2 <= gate."""
    n, m = len(prev_x), len(new_x)
    if n == 0 or m == 0:
        return []
    qq = q if q is not None else [(0.0, 0.0)] * n
    cost = [[_d2(prev_x[i], prev_c[i], new_x[j], new_c[j], qq[i]) for j in range(m)] for i in range(n)]
    if n == 1 and m == 1:
        return [(0, 0)] if cost[0][0] <= gate else []
    big = 1e12
    cm = np.array([[v if v <= gate else big for v in row] for row in cost])
    r, k = linear_sum_assignment(cm)
    return [(int(i), int(j)) for i, j in zip(r, k) if cm[i, j] < big]


@dataclass
class _Track:
    id: int
    x: tuple               # (f, zeta)
    c: list                # 2x2 nested list
    harmonic: int = 0
    missed: int = 0


@dataclass
class ModeTracker:
    """Mode ids for one channel. ``assign`` takes the window's pole dicts (f_hz, zeta, f_sd, cov_fz)."""

    q_f: float = 0.02
    q_zeta: float = 0.01
    max_missed: int = 5
    gate: float = GATE_D2
    tracks: list = field(default_factory=list)
    next_id: int = 0
    _shortcut: ClassVar[bool] = True   # _assign_one for one pole and at most one track (tests switch it off)

    def reset(self) -> None:
        self.tracks = []
        self.next_id = 0

    def assign(self, poles: list[dict], f_rot: float = float("nan"), tol: float = 0.02,
               sigma: float = 3.0) -> tuple[list[int], list[int]]:
        """Mode id and harmonic k for each pole, in input order; updates the tracks."""
        n = len(poles)
        tracks = self.tracks
        if n == 1 and len(tracks) <= 1 and self._shortcut:
            return self._assign_one(poles[0], f_rot, tol, sigma)
        for t in tracks:
            t.missed += 1
        if n == 0:
            self.tracks = [t for t in tracks if t.missed <= self.max_missed]
            return [], []
        # "f_track" (optional): the frequency to track on, e.g. signed by the whirl direction so
        # that a forward and a backward mode at the same |f| never swap ids
        nx = [(float(p.get("f_track", p["f_hz"])), float(p["zeta"])) for p in poles]
        nc = [_as_cov(p["cov_fz"]) for p in poles]
        if not tracks:
            pairs = ()
        elif n == 1 and len(tracks) == 1:   # the common case: one mode, one track (assign's shortcut)
            t = tracks[0]
            d2 = _d2(t.x, t.c, nx[0], nc[0], ((self.q_f * abs(t.x[0])) ** 2, self.q_zeta ** 2))
            pairs = ((0, 0),) if d2 <= self.gate else ()
        else:
            q = [((self.q_f * abs(t.x[0])) ** 2, self.q_zeta ** 2) for t in tracks]
            pairs = assign([t.x for t in tracks], [t.c for t in tracks], nx, nc, self.gate, q)
        matched = {pj: tracks[ti] for ti, pj in pairs}
        ids = [-1] * n
        harm = [0] * n
        for j, p in enumerate(poles):
            k = harmonic_order(float(p["f_hz"]), float(p.get("f_sd", math.nan)), f_rot, tol, sigma)
            t = matched.get(j)
            if t is None:
                t = _Track(id=self.next_id, x=nx[j], c=nc[j], harmonic=k, missed=0)
                self.next_id += 1
                tracks.append(t)
                harm[j] = k
            else:
                harm[j] = k if (k and t.harmonic == k) else 0
                t.x, t.c, t.harmonic, t.missed = nx[j], nc[j], k, 0
            ids[j] = t.id
        if any(t.missed > self.max_missed for t in tracks):
            self.tracks = [t for t in tracks if t.missed <= self.max_missed]
        return ids, harm


    def _assign_one(self, p: dict, f_rot: float, tol: float, sigma: float) -> tuple[list[int], list[int]]:
        """:meth:`assign` of one pole with at most one live track (a channel's usual window),
        step for step the same decisions without the general bookkeeping."""
        x = (float(p.get("f_track", p["f_hz"])), float(p["zeta"]))
        c = _as_cov(p["cov_fz"])
        k = harmonic_order(float(p["f_hz"]), float(p.get("f_sd", math.nan)), f_rot, tol, sigma)
        if self.tracks:
            t = self.tracks[0]
            t.missed += 1
            if _d2(t.x, t.c, x, c, ((self.q_f * abs(t.x[0])) ** 2, self.q_zeta ** 2)) <= self.gate:
                h = k if (k and t.harmonic == k) else 0
                t.x, t.c, t.harmonic, t.missed = x, c, k, 0
                return [t.id], [h]
        t = _Track(id=self.next_id, x=x, c=c, harmonic=k, missed=0)
        self.next_id += 1
        self.tracks = [u for u in self.tracks if u.missed <= self.max_missed] + [t]
        return [t.id], [k]


def _as_cov(c) -> list:
    """A 2x2 covariance (nested lists, tuples or an array) as nested lists of floats, non-finite
    entries 0."""
    if isinstance(c, np.ndarray):
        return np.where(np.isfinite(c), c, 0.0).tolist()
    isfin = math.isfinite
    if len(c) == 2 and len(c[0]) == 2 and len(c[1]) == 2:
        (a, b), (d, e) = c
        return [[a if isfin(a) else 0.0, b if isfin(b) else 0.0], [d if isfin(d) else 0.0, e if isfin(e) else 0.0]]
    return [[v if isfin(v) else 0.0 for v in row] for row in c]
