"""`polewatch classify`: fault recognition from AR-pole patterns on measured records.

    polewatch classify train   --data DIR|FILE --out classes.json [--dataset auto|cwru|wuhan]
                               [--method auto|physics|poles] [--bearing NAME|n=9,d=..mm,D=..mm]
                               [--load 0 --load 1] [--order P] [--max-windows N]
    polewatch classify predict --classes classes.json --input FILE|DIR [--windows]

``train`` with ``--method physics`` (default for bearing data, CWRU): bearing defect frequencies
from the geometry (``--bearing``, a catalog name of :mod:`service.recognition.bearing` or a
geometry) and the record's shaft speed, envelope spectrum of the band the AR poles point to,
defect-line prominences as features, one Gaussian class per label with a calibrated open-set
limit (:mod:`service.recognition.physics`); it writes a ``polewatch-recognition/2`` JSON model.
With ``--method poles`` (default for rotor data, WuHan) it writes one pole-pattern reference class
per label, a JSON list of ``schemas.classes.ReferenceClass`` loadable by the alarm engine
(``service.alarms.classes.load_classes``), the open-set limit in each ``source`` (``d2lim=``).

``predict`` prints one JSON object per record: ``record``, ``label`` (what the file says, if
anything), ``predicted`` (the nearest class, or ``unknown`` when the record's median window d^2
to it exceeds the class's calibrated limit), ``nearest``, ``distance`` and ``limit`` (sqrt d^2,
in sigma), ``severity`` (physics: the defect family that stands out, its envelope line
amplitude, prominence, the analysed pole's damping and band; poles: the least damped slot pole's
damping), ``windows``, ``votes``, ``d2_mean``. With ``--windows`` the per-window decisions are
included. Exit status 2 with a message on unusable input.
"""
from __future__ import annotations

import json
from pathlib import Path

import typer

__all__ = ["register"]


def _fail(msg: str) -> None:
    typer.echo(f"polewatch classify: {msg}", err=True)
    raise typer.Exit(2)


def _load(path: Path, channel: str | None = None):
    from service.recognition.data import detect_dataset, load_cwru, load_cwru_file, load_wuhan, load_wuhan_file

    kind = detect_dataset(path)
    if kind == "cwru":
        ch = channel or "de"
        return kind, (load_cwru(path, ch) if path.is_dir() else [load_cwru_file(path, ch)])
    return kind, (load_wuhan(path) if path.is_dir() else load_wuhan_file(path))


def train_cmd(
    data: Path = typer.Option(..., "--data", help="folder (or file) of labelled records"),
    out: Path = typer.Option(..., "--out", help="classes.json to write"),
    dataset: str = typer.Option("auto", help="auto | cwru | wuhan"),
    load: list[int] = typer.Option(None, "--load", help="CWRU: train on these motor loads [hp] only"),
    order: int = typer.Option(None, help="AR order (default per data set)"),
    max_windows: int = typer.Option(None, help="at most this many windows per record (spread evenly)"),
    method: str = typer.Option("auto", help="auto | physics (bearing envelope) | poles (AR pole pattern)"),
    bearing: str = typer.Option(None, help="physics: catalog name (cwru-de-6205, cwru-fe-6203) or "
                                           "n=9,d=7.94mm,D=39.04mm[,angle=0deg]; default by channel"),
) -> None:
    """Train reference classes (one per label) and write them as classes.json."""
    from dataclasses import replace

    from polewatch.progress import working
    from service.alarms.classes import dump_classes
    from service.recognition.bearing import parse_bearing
    from service.recognition.physics import BearingRecipe, train_bearing
    from service.recognition.pipeline import train

    if method not in ("auto", "physics", "poles"):
        _fail(f"--method must be auto, physics or poles, got {method!r}")
    try:
        kind, recs = _load(data)
        if dataset != "auto" and dataset != kind:
            _fail(f"{data} holds {kind} records, not {dataset}")
        use = method if method != "auto" else ("physics" if kind == "cwru" else "poles")
        if use == "physics" and kind != "cwru":
            _fail(f"--method physics needs bearing records with a shaft speed (cwru), {data} holds {kind}")
        if load:
            recs = [r for r in recs if r.meta.get("motor_load_hp") in set(load)]
            if not recs:
                _fail(f"no records with motor load in {load}")
        note = f"{kind} {len(recs)} records" + (f" loads {sorted(set(load))}" if load else "")
        if use == "physics":
            recipe = BearingRecipe()
            if bearing:
                parse_bearing(bearing)  # a clear error now rather than at predict time
                recipe = replace(recipe, bearing=bearing)
            if order:
                recipe = replace(recipe, order=int(order))
            with working(f"training on {len(recs)} {kind} records"):
                bm = train_bearing(recs, recipe, max_windows, note)
            Path(out).write_text(json.dumps(bm.to_json(), indent=1))
            summary = {c.name: c.n for c in bm.classes}
            features = recipe.features
        else:
            with working(f"training on {len(recs)} {kind} records"):
                classes, _ = train(recs, kind, order=order, max_windows=max_windows, note=note)
            dump_classes(classes, out)
            summary, features = {c.name: c.n for c in classes}, classes[0].features
    except (OSError, ValueError) as exc:
        _fail(str(exc))
    typer.echo(json.dumps({"out": str(out), "dataset": kind, "method": use, "records": len(recs),
                           "classes": summary, "features": features}))


def predict_cmd(
    classes: Path = typer.Option(..., "--classes", help="classes.json written by `classify train`"),
    input: Path = typer.Option(..., "--input", help="record file (or folder) to classify"),
    windows: bool = typer.Option(False, "--windows", help="also print the class of every window"),
    max_windows: int = typer.Option(None, help="at most this many windows per record"),
) -> None:
    """Classify records with trained classes; one JSON line per record."""
    from service.recognition.classifier import spec_of
    from service.recognition.physics import FORMAT, BearingModel, predict_bearing
    from service.recognition.pipeline import classify

    try:
        doc = json.loads(Path(classes).read_text())
        if isinstance(doc, dict) and doc.get("format") == FORMAT:
            bm = BearingModel.from_json(doc)
            kind, recs = _load(input, bm.recipe.channel)
            if kind != bm.recipe.dataset:
                _fail(f"classes were trained on {bm.recipe.dataset} data, {input} holds {kind} records")
            lines = [predict_bearing(r, bm, max_windows) for r in recs]
        else:
            from service.alarms.classes import load_classes

            cls = load_classes(classes)
            spec = spec_of(cls)
            kind, recs = _load(input, spec.channel if spec.dataset == "cwru" else None)
            if kind != spec.dataset:
                _fail(f"classes were trained on {spec.dataset} data, {input} holds {kind} records")
            results, _, per_window = classify(recs, cls, max_windows)
            lines = [{"record": r.record, "label": r.label, "predicted": r.predicted, "nearest": r.nearest,
                      "distance": round(r.distance, 3), "limit": None if r.limit is None else round(r.limit, 3),
                      "severity": {k: round(v, 6) for k, v in r.severity.items()}, "windows": r.windows,
                      "votes": r.votes, "d2_mean": {k: round(v, 3) for k, v in r.d2_mean.items()},
                      "window_classes": w} for r, w in zip(results, per_window)]
    except (OSError, ValueError) as exc:
        _fail(str(exc))
    for line in lines:
        if not windows:
            line.pop("window_classes", None)
        typer.echo(json.dumps(line))


def register(app: typer.Typer) -> None:
    sub = typer.Typer(no_args_is_help=True, help="Fault recognition: train reference classes, classify records.")
    sub.command("train")(train_cmd)
    sub.command("predict")(predict_cmd)
    app.add_typer(sub, name="classify")
