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

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

__all__ = ["ModeTracker", "harmonic_order", "assign"]

GATE_D2 = 13.8155  # chi2.ppf(0.999, 2)


def harmonic_order(f_hz: float, f_sd: float, f_rot: float, tol: float = 0.02, sigma: float = 3.0,
                   k_max: int = 8) -> int:
    """k in 1..k_max when ``|f - k f_rot| <= max(tol k f_rot, sigma f_sd)`` is not wide enough to be
    meaningless (``sigma f_sd`` capped at ``tol k f_rot * 2``), else 0. f_rot [Hz] nan -> 0."""
    if not (np.isfinite(f_rot) and f_rot > 0 and np.isfinite(f_hz)):
        return 0
    k = int(round(f_hz / f_rot))
    if not 1 <= k <= k_max:
        return 0
    band = tol * k * f_rot
    sd_band = min(sigma * f_sd, 2 * band) if np.isfinite(f_sd) else 0.0
    return k if abs(f_hz - k * f_rot) <= max(band, sd_band) else 0


def assign(prev_x: np.ndarray, prev_c: np.ndarray, new_x: np.ndarray, new_c: np.ndarray,
           gate: float = GATE_D2) -> list[tuple[int, int]]:
    """Hungarian assignment of new points ``(m, 2)`` to previous ``(n, 2)`` with covariances
    ``(.., 2, 2)``; returns matched (prev index, new index) pairs with d^2 <= gate."""
    if len(prev_x) == 0 or len(new_x) == 0:
        return []
    d = new_x[None, :, :] - prev_x[:, None, :]
    cov = prev_c[:, None] + new_c[None, :]
    a, b, c = cov[..., 0, 0], cov[..., 0, 1], cov[..., 1, 1]
    det = a * c - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        d2 = (c * d[..., 0] ** 2 - 2 * b * d[..., 0] * d[..., 1] + a * d[..., 1] ** 2) / det
    d2 = np.where((det > 0) & np.isfinite(d2), d2, np.inf)
    big = 1e12
    cost = np.where(d2 <= gate, d2, big)
    r, k = linear_sum_assignment(cost)
    return [(int(i), int(j)) for i, j in zip(r, k) if cost[i, j] < big]


@dataclass
class _Track:
    id: int
    x: np.ndarray          # (f, zeta)
    c: np.ndarray          # 2x2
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

    def reset(self) -> None:
        self.tracks = []
        self.next_id = 0

    def assign(self, poles: list[dict], f_rot: float = float("nan"), tol: float = 0.02,
               sigma: float = 3.0) -> tuple[list[int], list[int]]:
        """Mode id and harmonic k for each pole, in input order; updates the tracks."""
        n = len(poles)
        if n == 0:
            for t in self.tracks:
                t.missed += 1
            self.tracks = [t for t in self.tracks if t.missed <= self.max_missed]
            return [], []
        nx = np.array([[p["f_hz"], p["zeta"]] for p in poles], float)
        nc = np.array([np.asarray(p["cov_fz"], float) for p in poles])
        nc = np.where(np.isfinite(nc), nc, 0.0)
        if self.tracks:
            px = np.array([t.x for t in self.tracks])
            q = np.zeros((len(self.tracks), 2, 2))
            q[:, 0, 0] = (self.q_f * px[:, 0]) ** 2
            q[:, 1, 1] = self.q_zeta ** 2
            pc = np.array([t.c for t in self.tracks]) + q
            pairs = assign(px, pc, nx, nc, self.gate)
        else:
            pairs = []
        ids = [-1] * n
        harm = [0] * n
        matched_tracks = set()
        for ti, pj in pairs:
            t = self.tracks[ti]
            ids[pj] = t.id
            matched_tracks.add(ti)
        for ti, t in enumerate(self.tracks):
            if ti not in matched_tracks:
                t.missed += 1
        by_id = {t.id: t for t in self.tracks}
        for j in range(n):
            k = harmonic_order(nx[j, 0], float(poles[j].get("f_sd", np.nan)), f_rot, tol, sigma)
            if ids[j] < 0:
                t = _Track(id=self.next_id, x=nx[j], c=nc[j], harmonic=k)
                self.next_id += 1
                self.tracks.append(t)
                ids[j] = t.id
                harm[j] = k
            else:
                t = by_id[ids[j]]
                harm[j] = k if (k and t.harmonic == k) else 0
                t.x, t.c, t.harmonic, t.missed = nx[j], nc[j], k, 0
        self.tracks = [t for t in self.tracks if t.missed <= self.max_missed]
        return ids, harm
