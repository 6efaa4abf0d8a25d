"""RK-4 kit (measured, doi 10.5281/zenodo.23152815): model vs run-up, and balancing, one JSON line.

    .venv/bin/python bench/rk4.py [--figures docs/figures] [--folds 10] [--quick]

1. ``diagnose_bode`` on runup_1x.csv: identified poles with intervals, nominal / calibrated /
   candidate held-out errors, the cause;
2. condition-level evaluation on features_dev.csv (whole conditions held out, grouped K-fold and
   leave-one-condition-out): (a) nominal, (b) extended (Bode diagnosis + frame on the training
   conditions), (b') extended without the run-up, (c) empirical, beside the study's figures;
3. prediction time for every condition of a sealed copy of the features file (labels emptied),
   with the empirical method's time in the same run as the peer;
4. with --figures: rk4_bode.png (measured vs nominal vs calibrated vs extended Bode and polar) and
   rk4_unbalance.png (estimated vs applied unbalance, held-out, per method).
Never touches the conditions that are not in features_dev.csv.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from service.balance.data import read_conditions
from service.balance.evaluate import STUDY, cross_validate
from service.balance.methods import estimate, fit_influence
from service.diagnosis.bode.diagnose import diagnose_bode
from service.diagnosis.bode.io import read_bode

ROOT = Path(__file__).resolve().parents[1]
# shared/ lies beside the checkout (CI clones it so); POLEWATCH_SHARED overrides
DATA = Path(os.environ.get("POLEWATCH_SHARED", ROOT.parent / "shared")) / "data" / "measured" / "rk4"


def _sealed(src: Path, dst: Path) -> None:
    with src.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    cols = list(rows[0])
    for r in rows:
        for c in cols:
            if c.startswith(("U1_", "U2_")) or c in ("disk1_loaded", "disk2_loaded"):
                r[c] = ""
        r["labeled"], r["config"], r["block"] = "0", "sealed", "blind"
    with dst.open("w", newline="") as fh:
        w = csv.DictWriter(fh, cols)
        w.writeheader()
        w.writerows(rows)


def _round(d, nd=4):
    if isinstance(d, dict):
        return {k: _round(v, nd) for k, v in d.items()}
    if isinstance(d, (list, tuple)):
        return [_round(v, nd) for v in d]
    if isinstance(d, float):
        return round(d, nd)
    return d


def _unbalance_figure(cv: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [("nominal", "(a) nominal"), ("extended", "(b) extended"), ("empirical", "(c) empirical")]
    fig, ax = plt.subplots(2, 3, figsize=(13, 8))
    for j, (m, label) in enumerate(names):
        pr = cv["methods"][m]["predictions"]
        est = np.array([[complex(*u) for u in v["est_gmm"]] for v in pr.values()]).ravel()
        tru = np.array([[complex(*u) for u in v["true_gmm"]] for v in pr.values()]).ravel()
        met = cv["methods"][m]["metrics"]
        a = ax[0, j]
        a.plot(np.abs(tru), np.abs(est), "o", ms=4, alpha=0.6)
        lim = max(65, float(np.max(np.abs(est))) * 1.05)
        a.plot([0, lim], [0, lim], "k--", lw=0.8)
        a.set_xlim(0, lim)
        a.set_ylim(0, lim)
        a.set_title(f"{label}: RMSE {met['rmse_gmm']:.2f} g mm")
        a.set_xlabel("applied |U| [g mm]")
        a.set_ylabel("estimated |U| [g mm]")
        b = ax[1, j]
        big = np.abs(tru) >= 24
        b.plot(np.degrees(np.angle(tru[big])), np.degrees(np.angle(est[big])), "o", ms=4, alpha=0.6)
        b.plot([-180, 180], [-180, 180], "k--", lw=0.8)
        b.set_title(f"angle, |U| >= 24 g mm: mean error {met['phase_deg']:.1f} deg")
        b.set_xlabel("applied angle [deg]")
        b.set_ylabel("estimated angle [deg]")
    fig.suptitle("RK-4 balancing campaign (doi 10.5281/zenodo.23152815), held-out conditions, "
                 f"{cv['protocol'].split(',')[0]}; study: physics RMSE 8.81 g mm / 22.9 deg")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, default=DATA)
    ap.add_argument("--figures", type=Path, default=None)
    ap.add_argument("--folds", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="smoke run: 5 folds, no LOCO, no figures")
    a = ap.parse_args()
    out: dict = {"bench": "rk4", "data_doi": "10.5281/zenodo.23152815"}
    t0 = time.perf_counter()
    rpm, H, _ = read_bode(a.data / "runup_1x.csv")
    d = diagnose_bode(rpm, H, "rk4")
    out["diagnose_bode_s"] = time.perf_counter() - t0
    out["modes"] = [{k: m[k] for k in ("rpm", "rpm_ci", "zeta", "zeta_ci")} for m in d["modes"]["modes"]]
    out["cause"] = d["cause"]
    out["gain"] = d["gain"]
    c = d["calibration"]
    out["bode_heldout_um"] = {"nominal": c["nominal_heldout_error"], "calibrated": c["heldout_error"],
                              "modal_fit": c["modal_fit_heldout_error"],
                              **{x["cause"]: x["heldout_error_after"] for x in d["candidates"] if x["applicable"]}}
    out["calibration"] = {"stiffness_scale": c["stiffness_scale"], "zeta": c["zeta"], "gain_vs_nominal": c["gain_vs_nominal"]}
    out["first_critical_rpm"] = d["residuals_nominal"]["first_critical_rpm"]

    conds = read_conditions(a.data / "features_dev.csv")
    folds = 5 if a.quick else a.folds
    cv = cross_validate(conds, ("nominal", "extended", "empirical"), bode=d, folds=folds, seed=a.seed)
    cv_nb = cross_validate(conds, ("extended",), bode=None, folds=folds, seed=a.seed)
    out["protocol"] = cv["protocol"]
    out["heldout"] = {m: v["metrics"] for m, v in cv["methods"].items()}
    out["heldout"]["extended_without_runup"] = cv_nb["methods"]["extended"]["metrics"]
    if not a.quick:
        lo = cross_validate(conds, ("nominal", "extended", "empirical"), bode=d, folds=len(conds), seed=a.seed)
        out["loco"] = {m: v["metrics"] for m, v in lo["methods"].items()}
    out["study"] = STUDY

    with tempfile.TemporaryDirectory() as tmp:
        sealed = Path(tmp) / "sealed.csv"
        _sealed(a.data / "features_dev.csv", sealed)
        timing = {}
        for m, kw in (("extended", {"bode": d}), ("empirical", {})):
            t = time.perf_counter()
            inf = fit_influence(m, read_conditions(a.data / "features_dev.csv"), **kw)
            est = estimate(inf, read_conditions(sealed))
            timing[m] = time.perf_counter() - t
        timing["conditions"] = len(est)
        timing["extended_with_runup_diagnosis_s"] = timing["extended"] + out["diagnose_bode_s"]
        timing["ratio_extended_to_empirical"] = timing["extended"] / timing["empirical"]
        out["sealed_prediction_s"] = timing
    if a.figures and not a.quick:
        from service.diagnosis.bode.report import plot_bode

        a.figures.mkdir(parents=True, exist_ok=True)
        plot_bode(d, a.figures / "rk4_bode.png",
                  f"RK-4 run-up, probe plane1_x (doi 10.5281/zenodo.23152815): cause {d['cause']}")
        _unbalance_figure(cv, a.figures / "rk4_unbalance.png")
        out["figures"] = [str(a.figures / "rk4_bode.png"), str(a.figures / "rk4_unbalance.png")]
    out["total_s"] = time.perf_counter() - t0
    print(json.dumps(_round(out)))


if __name__ == "__main__":
    main()
