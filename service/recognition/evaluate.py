"""Evaluation protocol for fault recognition on the measured data.

CWRU, cross-load: train on every record of motor load 0 and test on every record of load 1, then
the reverse. The normal record exists at load 0 only (its first 60 %); it is cut into two halves in
time, the first half going with load 0 and the second with load 1, so the normal class is tested
on unseen data but across time, not across load. Classes are fault *locations*
(normal / inner_race / ball / outer_race); the 7 and 21 mil records of a location are pooled.
Nothing (slot centres, class statistics, scaler of the baselines) is estimated from the test side.

WuHan: stratified k-fold over records (each record is one 0.5 s window, so a record never has
windows on both sides), repeated with different shuffles.

Accuracy is over windows (the unit that is classified); record-level accuracy (smallest summed
d^2 over a record's windows) is reported next to it for CWRU. Method ``poles_open`` is the pole
classifier with its open-set limits (a window beyond its class's ``d2lim`` is ``unknown`` and
counts as wrong). The bearing recogniser's protocol is :mod:`.protocol`.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from schemas.optional import require
from service.recognition import baseline as bl
from service.recognition.classifier import predict_record, predict_windows, spec_of
from service.recognition.data import CWRU_CLASSES, WUHAN_CLASSES, Record
from service.recognition.features import record_windows
from service.recognition.pipeline import default_spec, featurize, train


@dataclass
class FoldResult:
    name: str
    classes: list[str]
    y_true: list[str]
    pred: dict[str, list[str]]                 # method -> per-window predictions
    record_true: list[str] = field(default_factory=list)
    record_pred: list[str] = field(default_factory=list)

    def accuracy(self, method: str) -> float:
        return float(np.mean(np.array(self.pred[method]) == np.array(self.y_true)))

    def record_accuracy(self) -> float:
        return float(np.mean(np.array(self.record_pred) == np.array(self.record_true)))


def confusion(y_true: Sequence[str], y_pred: Sequence[str], classes: Sequence[str]) -> np.ndarray:
    """Counts (true class rows x predicted class columns); predictions outside ``classes`` are ignored."""
    idx = {c: i for i, c in enumerate(classes)}
    m = np.zeros((len(classes), len(classes)), dtype=int)
    for t, p in zip(y_true, y_pred):
        if t in idx and p in idx:
            m[idx[t], idx[p]] += 1
    return m


def cwru_split(records: Sequence[Record], load: int) -> list[Record]:
    """Records of motor load ``load``.

    When the normal condition was recorded at one load only, its record is split in time: the
    first half stands for load 0, the second half for any other load.
    """
    normal_loads = {r.meta.get("motor_load_hp") for r in records if r.label == "normal"}
    out = []
    for r in records:
        if r.label == "normal" and len(normal_loads) == 1:
            h = len(r.x) // 2
            half = "first" if load == 0 else "second"
            out.append(replace(r, x=r.x[:h] if load == 0 else r.x[h:], name=f"{r.name}[{half} half]"))
        elif r.meta.get("motor_load_hp") == load:
            out.append(r)
    return out


def _baseline_windows(records: Sequence[Record], dataset: str, max_windows: int | None):
    """Raw windows for the baselines: the very windows the pole classifier sees, before decimation."""
    spec = default_spec(dataset)
    stat, env = [], []
    for r in records:
        win, fs = record_windows(r, replace(spec, decimate=1, window=spec.window * spec.decimate,
                                            hop=(spec.hop or spec.window) * spec.decimate), max_windows)
        stat.append(bl.stat_features(win))
        if dataset == "cwru":
            env.append(bl.envelope_features(win, fs, r.shaft_hz))
    return stat, env


def run_fold(name: str, train_recs: Sequence[Record], test_recs: Sequence[Record], dataset: str,
             classes_order: Sequence[str], max_windows: int | None = None, order: int | None = None) -> FoldResult:
    """Train the pole classifier and the baselines on ``train_recs``; predict ``test_recs``."""
    classes, _ = train(train_recs, dataset, order=order, max_windows=max_windows, note=name)
    spec = spec_of(classes)
    test_feats = featurize(test_recs, spec, max_windows)
    y_true, pole_pred, open_pred, rec_true, rec_pred = [], [], [], [], []
    for wf in test_feats:
        p = predict_windows(wf, classes)
        pole_pred += p
        open_pred += predict_windows(wf, classes, open_set=True)
        y_true += [wf.label] * len(p)
        rec_true.append(wf.label)
        rec_pred.append(predict_record(wf, classes)[0])

    stat_tr, env_tr = _baseline_windows(train_recs, dataset, max_windows)
    stat_te, env_te = _baseline_windows(test_recs, dataset, max_windows)
    y_tr = [r.label for r, s in zip(train_recs, stat_tr) for _ in range(len(s))]
    y_te = [r.label for r, s in zip(test_recs, stat_te) for _ in range(len(s))]
    if y_te != y_true:
        raise RuntimeError("baseline and pole windows differ; the comparison would not be fair")
    pred = {"poles": pole_pred, "poles_open": open_pred,
            "stats_knn": bl.KnnBaseline().fit(np.concatenate(stat_tr), y_tr).predict(np.concatenate(stat_te))}
    if env_tr:
        pred["envelope_knn"] = bl.KnnBaseline().fit(np.concatenate(env_tr), y_tr).predict(np.concatenate(env_te))
    return FoldResult(name, list(classes_order), y_true, pred, rec_true, rec_pred)


def evaluate_cwru(records: Sequence[Record], max_windows: int | None = None, order: int | None = None) -> list[FoldResult]:
    """Cross-load folds: load 0 -> load 1 and load 1 -> load 0."""
    folds = []
    for a, b in ((0, 1), (1, 0)):
        tr, te = cwru_split(records, a), cwru_split(records, b)
        if not tr or not te:
            raise ValueError(f"CWRU records of load {a} and {b} are both needed")
        folds.append(run_fold(f"cwru load {a} -> {b}", tr, te, "cwru", CWRU_CLASSES, max_windows, order))
    return folds


def evaluate_cwru_cross_size(records: Sequence[Record], max_windows: int | None = None,
                             order: int | None = None) -> list[FoldResult]:
    """Stress test, not an acceptance criterion: train on one fault size (both loads), test on
    the other (7 -> 21 mil and 21 -> 7 mil); the normal record is split in halves as above.
    Shows how far the classes carry to a fault size they have not seen."""
    sizes = sorted({r.meta.get("fault_size_mil") for r in records if r.label != "normal"})
    if len(sizes) != 2:
        raise ValueError(f"cross-size evaluation needs exactly two fault sizes, found {sizes}")
    normal = {h: [r for r in cwru_split(records, h) if r.label == "normal"] for h in (0, 1)}
    folds = []
    for (a, b), (ha, hb) in zip(((sizes[0], sizes[1]), (sizes[1], sizes[0])), ((0, 1), (1, 0))):
        tr = [r for r in records if r.label != "normal" and r.meta.get("fault_size_mil") == a] + normal[ha]
        te = [r for r in records if r.label != "normal" and r.meta.get("fault_size_mil") == b] + normal[hb]
        folds.append(run_fold(f"cwru size {a} -> {b} mil", tr, te, "cwru", CWRU_CLASSES, max_windows, order))
    return folds


def evaluate_wuhan(records: Sequence[Record], k: int = 5, repeats: int = 1, seed: int = 0,
                   order: int | None = None) -> list[FoldResult]:
    """Stratified k-fold by record, ``repeats`` shuffles; each fold a :class:`FoldResult`."""
    StratifiedKFold = require("sklearn.model_selection").StratifiedKFold

    y = np.array([r.label for r in records])
    folds = []
    for rep in range(repeats):
        skf = StratifiedKFold(n_splits=k, shuffle=True, random_state=seed + rep)
        for i, (tr, te) in enumerate(skf.split(np.zeros(len(y)), y)):
            folds.append(run_fold(f"wuhan rep {rep} fold {i}", [records[j] for j in tr], [records[j] for j in te],
                                  "wuhan", list(WUHAN_CLASSES.values()), None, order))
    return folds


def pooled(folds: Sequence[FoldResult], method: str) -> tuple[float, np.ndarray]:
    """Accuracy and confusion matrix over all windows of ``folds`` for ``method``."""
    t = [v for f in folds for v in f.y_true]
    p = [v for f in folds for v in f.pred[method]]
    return float(np.mean(np.array(t) == np.array(p))), confusion(t, p, folds[0].classes)
