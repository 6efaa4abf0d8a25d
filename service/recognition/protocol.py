"""Evaluation protocol of the bearing recogniser on CWRU, counted per record and per window.

Splits (records are files; nothing of a test record is used in training):

* cross-load: train on every record of motor load a, test on load b (0 -> 1, 1 -> 0);
* cross-size: train on one fault size at both loads, test on the other size (7 -> 21, 21 -> 7 mil);
* leave-one-fault-type-out (LOFO), on the cross-load folds: the left-out type is removed from
  training; all its records (both loads) are tested and must come out ``unknown``; the known types
  are tested on the other load as usual.

The normal condition exists as one recording (load 0, the first 60 % of it). It is cut in time
into ``NORMAL_PARTS`` disjoint segments, each counted as a record: the first half of the segments
go with the training side, the second half with the test side of every split. So the normal class
is tested on unseen time of the *same* recording, never across recordings or loads: a weaker test
than for the faults, said next to every figure.

Baselines in the same run on the very same windows: RMS/kurtosis/crest and the fixed-band envelope
peaks of :mod:`.baseline`, each standardised + 5-NN; a baseline's record decision is the majority
of its window decisions. Baselines are closed-set (they never say unknown).
"""
from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from service.recognition import baseline as bl
from service.recognition import model
from service.recognition.data import Record, windows
from service.recognition.openset import UNKNOWN
from service.recognition.physics import BearingRecipe, RecordAnalysis, analyse_record

NORMAL_PARTS = 4
CLASSES = ("normal", "inner_race", "ball", "outer_race")


def split_normal(records: Sequence[Record], parts: int = NORMAL_PARTS) -> list[Record]:
    """Records with every normal record cut in time into ``parts`` disjoint segments named
    ``<name>[i/parts]`` (meta ``part`` = i); other records unchanged."""
    out = []
    for r in records:
        if r.label != "normal":
            out.append(r)
            continue
        edges = np.linspace(0, len(r.x), parts + 1).astype(int)
        for i in range(parts):
            out.append(replace(r, name=f"{r.name}[{i}/{parts}]", x=r.x[edges[i]:edges[i + 1]],
                               meta=r.meta | {"part": i, "parts": parts}))
    return out


def normal_side(r: Record, side: int) -> bool:
    """Whether a normal segment belongs to side 0 (first half of the parts) or side 1."""
    return (r.meta["part"] < r.meta["parts"] // 2) == (side == 0)


@dataclass
class Cache:
    """Features and baseline features of every record, computed once (none is learned)."""

    recipe: BearingRecipe
    analysis: dict[str, RecordAnalysis] = field(default_factory=dict)
    stats: dict[str, np.ndarray] = field(default_factory=dict)
    env: dict[str, np.ndarray] = field(default_factory=dict)
    records: dict[str, Record] = field(default_factory=dict)

    def add(self, rec: Record, max_windows: int | None) -> None:
        an = analyse_record(rec, self.recipe, max_windows)
        win = windows(np.asarray(rec.x, float) - np.mean(rec.x), self.recipe.window, None, max_windows)
        self.analysis[rec.name] = an
        self.stats[rec.name] = bl.stat_features(win)
        self.env[rec.name] = bl.envelope_features(win, rec.fs, rec.shaft_hz)
        self.records[rec.name] = rec


def build_cache(records: Sequence[Record], recipe: BearingRecipe | None = None,
                max_windows: int | None = None) -> Cache:
    """Features of every record (normal cut by :func:`split_normal`), default recipe unless given."""
    c = Cache(recipe or BearingRecipe())
    for r in split_normal(records):
        c.add(r, max_windows)
    return c


@dataclass
class FoldResult:
    name: str
    record_true: list[str]
    window_true: list[str]
    record_pred: dict[str, list[str]]      # method -> per record
    window_pred: dict[str, list[str]]      # method -> per window
    record_names: list[str]
    distances: list[float]                 # physics: record d^2 to nearest class
    left_out: str | None = None

    def accuracy(self, method: str, unit: str = "record", only: Sequence[str] | None = None) -> float:
        """Fraction right; with ``only`` the samples whose true label is in ``only``."""
        t = self.record_true if unit == "record" else self.window_true
        p = (self.record_pred if unit == "record" else self.window_pred)[method]
        sel = [i for i, v in enumerate(t) if only is None or v in only]
        return float(np.mean([t[i] == p[i] for i in sel])) if sel else float("nan")

    def count(self, method: str, unit: str = "record", only: Sequence[str] | None = None) -> tuple[int, int]:
        t = self.record_true if unit == "record" else self.window_true
        p = (self.record_pred if unit == "record" else self.window_pred)[method]
        sel = [i for i, v in enumerate(t) if only is None or v in only]
        return sum(t[i] == p[i] for i in sel), len(sel)


def run_fold(cache: Cache, name: str, train: Sequence[str], test: Sequence[str], left_out: str | None = None,
             open_set: bool = True) -> FoldResult:
    """Train on the records named ``train``, test on ``test`` (names in ``cache``). With
    ``left_out``, records of that label are the open-set probes: their true answer is unknown."""
    rc = cache.recipe
    data = [cache.analysis[n].labelled() for n in train]
    classes = model.train(data, rc.features, q=rc.q, sd_floor=[rc.sd_floor_db] * len(rc.features),
                          class_order=[c for c in CLASSES if c != left_out], diagonal=rc.diagonal,
                          line_features=rc.line_features, line_level=rc.line_level, lines_decide=rc.lines_decide)

    def truth(lab):
        return UNKNOWN if lab == left_out else lab

    rt: list[str] = []
    wt: list[str] = []
    names: list[str] = []
    dist: list[float] = []
    rp: dict[str, list[str]] = {"physics": [], "stats_knn": [], "envelope_knn": []}
    wp: dict[str, list[str]] = {k: [] for k in rp}
    y_tr = [cache.analysis[n].label for n in train for _ in range(len(cache.analysis[n].x))]
    knn = {"stats_knn": bl.KnnBaseline().fit(np.concatenate([cache.stats[n] for n in train]), y_tr),
           "envelope_knn": bl.KnnBaseline().fit(np.concatenate([cache.env[n] for n in train]), y_tr)}
    for n in test:
        an = cache.analysis[n]
        t = truth(an.label)
        rt.append(t)
        names.append(n)
        wt += [t] * len(an.x)
        dec = model.predict_record(an.x, classes, open_set)
        rp["physics"].append(dec.predicted)
        dist.append(dec.d2)
        wp["physics"] += model.predict_windows(an.x, classes, open_set)
        for k, src in (("stats_knn", cache.stats), ("envelope_knn", cache.env)):
            p = knn[k].predict(src[n])
            wp[k] += p
            rp[k].append(Counter(p).most_common(1)[0][0])
    return FoldResult(name, rt, wt, rp, wp, names, dist, left_out)


def _meta(cache: Cache, n: str, key: str):
    return cache.records[n].meta.get(key)


def side_records(cache: Cache, side_of_normal: int, pick) -> list[str]:
    out = []
    for n, r in cache.records.items():
        if r.label == "normal":
            if normal_side(r, side_of_normal):
                out.append(n)
        elif pick(r):
            out.append(n)
    return out


def cross_load(cache: Cache, open_set: bool = True) -> list[FoldResult]:
    folds = []
    for a, b in ((0, 1), (1, 0)):
        tr = side_records(cache, 0 if a == 0 else 1, lambda r, a=a: r.meta.get("motor_load_hp") == a)
        te = side_records(cache, 1 if a == 0 else 0, lambda r, b=b: r.meta.get("motor_load_hp") == b)
        folds.append(run_fold(cache, f"load {a} -> {b}", tr, te, open_set=open_set))
    return folds


def cross_size(cache: Cache, open_set: bool = True) -> list[FoldResult]:
    sizes = sorted({int(r.meta["fault_size_mil"]) for r in cache.records.values() if r.label != "normal"})
    if len(sizes) != 2:
        raise ValueError(f"cross-size evaluation needs exactly two fault sizes, found {sizes}")
    folds = []
    for i, (a, b) in enumerate(((sizes[0], sizes[1]), (sizes[1], sizes[0]))):
        tr = side_records(cache, i, lambda r, a=a: r.meta.get("fault_size_mil") == a)
        te = side_records(cache, 1 - i, lambda r, b=b: r.meta.get("fault_size_mil") == b)
        folds.append(run_fold(cache, f"size {a} -> {b} mil", tr, te, open_set=open_set))
    return folds


def leave_one_type_out(cache: Cache) -> list[FoldResult]:
    """For every fault type and both load directions: train without the type (module doc)."""
    folds = []
    for left in CLASSES[1:]:
        for a, b in ((0, 1), (1, 0)):
            tr = side_records(cache, 0 if a == 0 else 1,
                       lambda r, a=a, left=left: r.meta.get("motor_load_hp") == a and r.label != left)
            te = side_records(cache, 1 if a == 0 else 0,
                       lambda r, b=b, left=left: r.meta.get("motor_load_hp") == b or r.label == left)
            folds.append(run_fold(cache, f"without {left}, load {a} -> {b}", tr, te, left_out=left))
    return folds


def pooled(folds: Sequence[FoldResult], method: str, unit: str = "record",
           only: Sequence[str] | None = None) -> tuple[int, int]:
    """(right, total) over ``folds``."""
    r = [f.count(method, unit, only) for f in folds]
    return sum(a for a, _ in r), sum(b for _, b in r)


def summary(folds: Sequence[FoldResult]) -> dict:
    """{fold: {method: {"record": [right, total], "window": [right, total]}}} plus, for folds with
    a left-out type, the same over the left-out records (``unknown``) and the known records, and
    the physics records that went wrong (name, truth, decision, d^2)."""
    out: dict[str, dict] = {}
    for f in folds:
        d: dict[str, object] = {m: {u: list(f.count(m, u)) for u in ("record", "window")} for m in f.record_pred}
        if f.left_out:
            d["physics_left_out"] = {u: list(f.count("physics", u, [UNKNOWN])) for u in ("record", "window")}
            d["physics_known"] = {u: list(f.count("physics", u, list(CLASSES))) for u in ("record", "window")}
        d["wrong"] = [[n, t, p, round(x, 2)] for n, t, p, x in
                      zip(f.record_names, f.record_true, f.record_pred["physics"], f.distances) if t != p]
        out[f.name] = d
    return out


def evaluate(cache: Cache) -> dict:
    """Every split of the module doc on ``cache``: {"cross_load", "cross_size", "lofo"} summaries
    and their pooled (right, total) per method and unit."""
    res = {}
    for key, folds in (("cross_load", cross_load(cache)), ("cross_size", cross_size(cache)),
                       ("lofo", leave_one_type_out(cache))):
        s = summary(folds)
        pool = {m: {u: list(pooled(folds, m, u)) for u in ("record", "window")} for m in folds[0].record_pred}
        if key == "lofo":
            pool["physics_left_out"] = {u: list(pooled(folds, "physics", u, [UNKNOWN])) for u in ("record", "window")}
            pool["physics_known"] = {u: list(pooled(folds, "physics", u, list(CLASSES))) for u in ("record", "window")}
        res[key] = {"folds": s, "pooled": pool}
    return res
