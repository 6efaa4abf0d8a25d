"""`polewatch classify`: fault recognition from AR-pole patterns on measured records.

    polewatch classify train   --data DIR|FILE --out classes.json [--dataset auto|cwru|wuhan]
                               [--load 0 --load 1] [--order P] [--max-windows N]
    polewatch classify predict --classes classes.json --input FILE|DIR [--windows]

``train`` identifies each record window by window (AR order per data set, see
:mod:`service.recognition.pipeline`), turns the dominant poles into (f, zeta) features and writes
one reference class per label: a JSON list of ``schemas.classes.ReferenceClass``, loadable by the
alarm engine (``service.alarms.classes.load_classes``). The feature recipe is kept in each class's
``source``, so ``predict`` needs nothing else.

``predict`` prints one JSON object per record: ``{"record", "label", "predicted", "windows",
"votes", "d2_mean"}`` (``label`` is what the file says, if anything; ``predicted`` is the class with
the smallest summed d^2 over the record's windows). With ``--windows`` the per-window classes are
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
) -> None:
    """Train reference classes (one per label) and write them as classes.json."""
    from polewatch.progress import working
    from service.alarms.classes import dump_classes
    from service.recognition.pipeline import train

    try:
        kind, recs = _load(data)
        if dataset != "auto" and dataset != kind:
            _fail(f"{data} holds {kind} records, not {dataset}")
        if load:
            recs = [r for r in recs if r.meta.get("motor_load_hp") in set(load)]
            if not recs:
                _fail(f"no records with motor load in {load}")
        note = f"{kind} {len(recs)} records" + (f" loads {sorted(set(load))}" if load else "")
        with working(f"training on {len(recs)} {kind} records"):
            classes, feats = train(recs, kind, order=order, max_windows=max_windows, note=note)
    except (OSError, ValueError) as exc:
        _fail(str(exc))
    dump_classes(classes, out)
    typer.echo(json.dumps({"out": str(out), "dataset": kind, "records": len(recs),
                           "classes": {c.name: c.n for c in classes}, "features": classes[0].features}))


def predict_cmd(
    classes: Path = typer.Option(..., "--classes", help="classes.json written by `classify train`"),
    input: Path = typer.Option(..., "--input", help="record file (or folder) to classify"),  # noqa: A002
    windows: bool = typer.Option(False, "--windows", help="also print the class of every window"),
    max_windows: int = typer.Option(None, help="at most this many windows per record"),
) -> None:
    """Classify records with trained classes; one JSON line per record."""
    from service.alarms.classes import load_classes
    from service.recognition.classifier import spec_of
    from service.recognition.pipeline import classify

    try:
        cls = load_classes(classes)
        spec = spec_of(cls)
        kind, recs = _load(input, spec.channel if spec.dataset == "cwru" else None)
        if kind != spec.dataset:
            _fail(f"classes were trained on {spec.dataset} data, {input} holds {kind} records")
        results, _, per_window = classify(recs, cls, max_windows)
    except (OSError, ValueError) as exc:
        _fail(str(exc))
    for r, w in zip(results, per_window):
        doc = {"record": r.record, "label": r.label, "predicted": r.predicted, "windows": r.windows,
               "votes": r.votes, "d2_mean": {k: round(v, 3) for k, v in r.d2_mean.items()}}
        if windows:
            doc["window_classes"] = w
        typer.echo(json.dumps(doc))


def register(app: typer.Typer) -> None:
    sub = typer.Typer(no_args_is_help=True, help="Fault recognition: train reference classes, classify records.")
    sub.command("train")(train_cmd)
    sub.command("predict")(predict_cmd)
    app.add_typer(sub, name="classify")
