"""Condition-level evaluation of the unbalance estimators: whole conditions held out.

Conditions (not acquisitions) are the unit: each fold of a grouped K-fold holds out whole
conditions, the influence coefficients and the noise covariance are fitted on the others, the
held-out conditions are estimated. Over the disk-points (two per condition) of every held-out
prediction:
  RMSE, MAE [g mm] and R^2 of the magnitude |U| (the study's regression target);
  vector RMSE [g mm] of the complex error U_est - U_true;
  phase error [deg]: mean |angle(U_est / U_true)| over disk-points with |U_true| >= 24 g mm;
  ROC-AUC of |U_est| separating loaded disk-points (|U_true| > 0) from balanced ones;
  coverage of the reported sd: share of held-out errors within 1.96 sd per real component.
"""
from __future__ import annotations

import numpy as np

from service.balance.data import GMM, Condition
from service.balance.methods import estimate, fit_influence

__all__ = ["PHASE_MIN_GMM", "STUDY", "cross_validate", "metrics"]

PHASE_MIN_GMM = 24.0
# The study's published condition-level figures (rig.md), for comparison only
STUDY = {"physics": {"r2": 0.623, "rmse_gmm": 8.81, "mae_gmm": 6.46, "phase_deg": 22.9, "auc": 0.812},
         "ml": {"r2": 0.531, "rmse_gmm": 9.84, "mae_gmm": 7.66, "phase_deg": 5.7},
         "hybrid": {"r2": 0.659, "rmse_gmm": 8.38, "mae_gmm": 6.25, "phase_deg": 6.1}}


def _auc(score: np.ndarray, positive: np.ndarray) -> float:
    """Mann-Whitney ROC-AUC (ties count one half)."""
    pos, neg = score[positive], score[~positive]
    if len(pos) == 0 or len(neg) == 0:
        return float("nan")
    gt = (pos[:, None] > neg[None, :]).sum() + 0.5 * (pos[:, None] == neg[None, :]).sum()
    return float(gt / (len(pos) * len(neg)))


def metrics(est: np.ndarray, true: np.ndarray, sd: np.ndarray | None = None) -> dict:
    """Figures of the module docstring; est, true (n, 2) complex [g mm], sd (n, 2) [g mm]."""
    e, t = np.asarray(est).ravel(), np.asarray(true).ravel()
    me, mt = np.abs(e), np.abs(t)
    big = mt >= PHASE_MIN_GMM
    ph = np.degrees(np.abs(np.angle(e[big] / t[big]))) if big.any() else np.array([np.nan])
    ss = float(np.sum((mt - mt.mean()) ** 2))
    out = {"n_conditions": len(np.asarray(est)), "n_disk_points": int(e.size),
           "rmse_gmm": float(np.sqrt(np.mean((me - mt) ** 2))), "mae_gmm": float(np.mean(np.abs(me - mt))),
           "r2": float(1 - np.sum((me - mt) ** 2) / ss) if ss > 0 else float("nan"),
           "vector_rmse_gmm": float(np.sqrt(np.mean(np.abs(e - t) ** 2))),
           "phase_deg": float(np.mean(ph)), "phase_median_deg": float(np.median(ph)), "phase_points": int(big.sum()),
           "auc": _auc(me, mt > 0)}
    if sd is not None:
        s = np.asarray(sd).ravel()
        z = (e - t) / s
        out["sd_coverage_95"] = float(np.mean(np.concatenate([np.abs(z.real) < 1.96, np.abs(z.imag) < 1.96])))
    return out


def cross_validate(conditions: list[Condition], methods=("nominal", "extended", "empirical"), rig="rk4", *,
                   bode: dict | None = None, folds: int = 10, seed: int = 0) -> dict:
    """Grouped K-fold over the labelled conditions for each method; returns per-method metrics
    and the held-out predictions ({condition_id: {"est": [u1, u2] g mm complex, "true": ...}})."""
    lab = [c for c in conditions if c.labelled]
    if len(lab) < folds:
        raise ValueError(f"{len(lab)} labelled conditions: too few for {folds} folds")
    perm = np.random.default_rng(seed).permutation(len(lab))
    parts = np.array_split(perm, folds)
    out = {"protocol": f"{folds}-fold grouped by condition (seed {seed}), repeats complex-averaged, "
                       f"{len(lab)} conditions, {2 * len(lab)} disk-points", "methods": {}, "study": STUDY}
    for m in methods:
        pred = {}
        for part in parts:
            held = {int(i) for i in part}
            train = [lab[i] for i in range(len(lab)) if i not in held]
            inf = fit_influence(m, train, rig, bode=bode)
            for e in estimate(inf, [lab[i] for i in sorted(held)]):
                pred[e["condition_id"]] = e
        E = np.array([pred[c.condition_id]["U"] for c in lab]) / GMM
        T = np.array([c.U for c in lab]) / GMM
        S = np.array([[pred[c.condition_id]["sd"]["disk1_gmm"], pred[c.condition_id]["sd"]["disk2_gmm"]] for c in lab])
        out["methods"][m] = {"metrics": metrics(E, T, S),
                             "predictions": {c.condition_id: {"est_gmm": [[u.real, u.imag] for u in E[i]],
                                                              "true_gmm": [[u.real, u.imag] for u in T[i]]}
                                             for i, c in enumerate(lab)}}
    return out


