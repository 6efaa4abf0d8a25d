"""Fault recognition on the measured data: pole classifier vs standard baselines, one run.

    .venv/bin/python bench/measured.py                   # full run, writes docs/figures/confusion_*.png
    .venv/bin/python bench/measured.py --quick           # 30 windows per CWRU record, no sweeps
    .venv/bin/python bench/measured.py --no-figures

Protocol (service/recognition/evaluate.py): CWRU trained on motor load 0 and tested on load 1, and
the reverse (normal record: halves in time); WuHan stratified 5-fold by record, repeated with
``--repeats`` shuffles. Every method sees the same windows; nothing is fitted on the test side.

Prints one JSON line:
  cwru: per fold {poles, poles_record, stats_knn, envelope_knn} accuracy, pooled accuracies and
        confusion matrices (rows true, columns predicted, class order in ``classes``);
  wuhan: pooled accuracy of {poles, stats_knn} over all folds and repeats, min/max over folds,
         confusion matrices;
  cwru_cross_size: pole classifier, train on one fault size (both loads) and test on the other;
  cwru_physics: the bearing recogniser (service/recognition/protocol.py): cross-load, cross-size and
        leave-one-fault-type-out, [right, total] per record and per window, beside the baselines
        on the same windows, and the records that went wrong;
  sweep: pole accuracy against AR order (CWRU min over the two folds, WuHan pooled) and against
         the AR estimator at the default order -- how much the result depends on these choices;
  seconds: wall time of the run.
Not part of the test suite.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from service.recognition import evaluate as ev  # noqa: E402
from service.recognition import pipeline, protocol  # noqa: E402
from service.recognition.data import load_cwru, load_wuhan  # noqa: E402

METHODS = ("poles", "stats_knn", "envelope_knn")
LABELS = {"poles": "AR poles + Mahalanobis", "stats_knn": "RMS/kurtosis/crest + 5-NN",
          "envelope_knn": "envelope peaks + 5-NN"}


def _cm(folds, method):
    acc, cm = ev.pooled(folds, method)
    return round(acc, 4), cm.tolist()


def run_cwru(recs, max_windows):
    folds = ev.evaluate_cwru(recs, max_windows=max_windows)
    out = {"classes": folds[0].classes, "folds": {}}
    for f in folds:
        out["folds"][f.name] = {m: round(f.accuracy(m), 4) for m in f.pred} | {
            "poles_record": round(f.record_accuracy(), 4), "windows": len(f.y_true)}
    out["pooled"] = {m: _cm(folds, m)[0] for m in METHODS}
    out["confusion"] = {m: _cm(folds, m)[1] for m in METHODS}
    out["confusion_per_fold"] = {f.name: {m: ev.confusion(f.y_true, f.pred[m], f.classes).tolist() for m in METHODS}
                                 for f in folds}
    return out, folds


def run_wuhan(recs, repeats):
    folds = ev.evaluate_wuhan(recs, k=5, repeats=repeats)
    accs = {m: [f.accuracy(m) for f in folds] for m in ("poles", "poles_open", "stats_knn")}
    out = {"classes": folds[0].classes, "folds": len(folds), "repeats": repeats,
           "pooled": {m: _cm(folds, m)[0] for m in accs},
           "fold_min": {m: round(min(v), 4) for m, v in accs.items()},
           "fold_max": {m: round(max(v), 4) for m, v in accs.items()},
           "confusion": {m: _cm(folds, m)[1] for m in accs}}
    return out, folds


def _with_spec(dataset, **change):
    """Temporarily change a default recipe (the sweep only; the defaults are what ships)."""
    class _Ctx:
        def __enter__(self):
            self.old = pipeline.DEFAULT_SPECS[dataset]
            pipeline.DEFAULT_SPECS[dataset] = replace(self.old, **change)

        def __exit__(self, *exc):
            pipeline.DEFAULT_SPECS[dataset] = self.old
    return _Ctx()


def sweep(cwru, wuhan, max_windows):
    out = {"cwru_order": {}, "wuhan_order": {}, "cwru_method": {}, "wuhan_method": {}}
    for p in (6, 8, 10, 12, 14, 16):
        with _with_spec("cwru", order=p):
            folds = ev.evaluate_cwru(cwru, max_windows=max_windows)
        out["cwru_order"][p] = round(min(f.accuracy("poles") for f in folds), 4)
    for p in (4, 6, 8, 10, 12):
        with _with_spec("wuhan", order=p):
            out["wuhan_order"][p] = round(ev.pooled(ev.evaluate_wuhan(wuhan), "poles")[0], 4)
    for m in ("ls", "burg", "modified_covariance", "yule_walker"):
        with _with_spec("cwru", method=m):
            folds = ev.evaluate_cwru(cwru, max_windows=max_windows)
        out["cwru_method"][m] = round(min(f.accuracy("poles") for f in folds), 4)
        with _with_spec("wuhan", method=m):
            out["wuhan_method"][m] = round(ev.pooled(ev.evaluate_wuhan(wuhan), "poles")[0], 4)
    return out


def _plot_matrix(ax, cm, classes, title):
    cm = np.asarray(cm, dtype=float)
    frac = cm / np.maximum(cm.sum(1, keepdims=True), 1)
    ax.imshow(frac, vmin=0, vmax=1, cmap="Blues")
    for i in range(len(classes)):
        for j in range(len(classes)):
            ax.text(j, i, f"{int(cm[i, j])}", ha="center", va="center", fontsize=8,
                    color="white" if frac[i, j] > 0.5 else "black")
    ax.set_xticks(range(len(classes)), classes, rotation=35, ha="right", fontsize=8)
    ax.set_yticks(range(len(classes)), classes, fontsize=8)
    ax.set_title(title, fontsize=9)


def figures(cwru_res, cwru_folds, wuhan_res, outdir: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    outdir.mkdir(parents=True, exist_ok=True)
    classes = cwru_res["classes"]
    fig, axes = plt.subplots(len(cwru_folds), len(METHODS), figsize=(11, 7.2), constrained_layout=True)
    for r, f in enumerate(cwru_folds):
        for c, m in enumerate(METHODS):
            cm = ev.confusion(f.y_true, f.pred[m], classes)
            _plot_matrix(axes[r, c], cm, classes, f"{f.name}\n{LABELS[m]}: {f.accuracy(m):.1%}")
    for ax in axes[:, 0]:
        ax.set_ylabel("true", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("predicted", fontsize=8)
    fig.suptitle("CWRU drive end, cross-load (train one load, test the other); window counts", fontsize=10)
    fig.savefig(outdir / "confusion_cwru.png", dpi=110)
    plt.close(fig)

    classes = wuhan_res["classes"]
    fig, axes = plt.subplots(1, 2, figsize=(7.5, 3.9), constrained_layout=True)
    for ax, m in zip(axes, ("poles", "stats_knn")):
        _plot_matrix(ax, wuhan_res["confusion"][m], classes, f"{LABELS[m]}: {wuhan_res['pooled'][m]:.1%}")
        ax.set_xlabel("predicted", fontsize=8)
    axes[0].set_ylabel("true", fontsize=8)
    fig.suptitle(f"WuHan rotor rig, stratified 5-fold by record x {wuhan_res['repeats']} shuffles; record counts",
                 fontsize=10)
    fig.savefig(outdir / "confusion_wuhan.png", dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="30 windows per CWRU record, 1 WuHan repeat, no sweeps")
    ap.add_argument("--repeats", type=int, default=5, help="WuHan shuffles of the 5-fold split")
    ap.add_argument("--no-figures", action="store_true")
    ap.add_argument("--no-sweep", action="store_true")
    ap.add_argument("--figures-dir", type=Path, default=ROOT / "docs" / "figures")
    a = ap.parse_args()
    t0 = time.perf_counter()
    cwru, wuhan = load_cwru(), load_wuhan()
    mw = 30 if a.quick else None
    cwru_res, cwru_folds = run_cwru(cwru, mw)
    wuhan_res, _ = run_wuhan(wuhan, 1 if a.quick else a.repeats)
    res = {"bench": "measured", "cwru": cwru_res, "wuhan": wuhan_res}
    size_folds = ev.evaluate_cwru_cross_size(cwru, max_windows=mw)
    res["cwru_cross_size"] = {f.name: {m: round(f.accuracy(m), 4) for m in f.pred}
                              | {"poles_record": round(f.record_accuracy(), 4)} for f in size_folds}
    res["cwru_physics"] = protocol.evaluate(protocol.build_cache(cwru))
    if not (a.quick or a.no_sweep):
        res["sweep"] = sweep(cwru, wuhan, 30)
    if not a.no_figures:
        figures(cwru_res, cwru_folds, wuhan_res, a.figures_dir)
        res["figures"] = [str(a.figures_dir / "confusion_cwru.png"), str(a.figures_dir / "confusion_wuhan.png")]
    res["seconds"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(res))


if __name__ == "__main__":
    main()
