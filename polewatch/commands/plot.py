"""`polewatch plot poles|campbell|waterfall|orbit|figures`: static pictures (matplotlib).

    polewatch plot poles --input ref.json --input loose.json --label reference --label looseness --out fig.png
    polewatch plot campbell --input poles.json --out campbell.png
    polewatch plot waterfall --input run.npz --out waterfall.png [--complex] [--speed-col speed_rpm]
    polewatch plot orbit --input run.npz --out orbit.png --start 50 --duration 0.2
    polewatch plot figures [--out docs/figures] [--only campbell]     (`make figures`)
"""
from __future__ import annotations

from pathlib import Path
from typing import NoReturn

import typer

from schemas.optional import MissingExtra, require

plot_app = typer.Typer(no_args_is_help=True, add_completion=False, help="Static plots (PNG/SVG/PDF) of poles and records.")


@plot_app.callback()
def _needs_matplotlib() -> None:
    """Static plots (PNG/SVG/PDF) of poles and records."""
    try:
        require("matplotlib")
    except MissingExtra as exc:
        _fail(str(exc))


def _fail(msg: str) -> NoReturn:
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(2)


def _read_record(path: Path, x: str, y: str, speed_col: str | None, fs: float | None):
    """(columns, fs) of a recording in any format the replay source reads."""
    from edge.sources.replay import ReplayError, read_table

    try:
        table = read_table(path)
    except (ReplayError, ValueError) as exc:
        _fail(str(exc))
    cols = table.columns
    rate = fs or table.fs
    if not rate and "t" in cols:
        from service.ident.io import RecordError, record_fs

        try:
            rate = record_fs(cols["t"])
        except RecordError as exc:
            _fail(f"{path}: {exc}; pass --fs")
    if not rate:
        _fail(f"{path} does not say its sampling frequency (no time column t): pass --fs")
    for name in (x, y) + ((speed_col,) if speed_col else ()):
        if name and name not in cols:
            _fail(f"{path} has no column {name!r} (columns: {', '.join(cols)})")
    return cols, float(rate)


@plot_app.command("poles")
def poles_cmd(
    input: list[Path] = typer.Option(..., "--input", "-i",
                                     help="pole JSON of `polewatch identify`; repeat to compare conditions"),
    out: Path = typer.Option(..., "--out", "-o", help="output image (.png, .svg, .pdf)"),
    label: list[str] = typer.Option([], help="one label per --input (default: file stem)"),
    sigma: float = typer.Option(3.0, help="ellipse size in standard deviations (3: 98.89 % in 2-D)"),
    group_by: str = typer.Option("channel", help="with one input: group by channel, mode or none"),
    harmonics: bool = typer.Option(False, help="also draw poles locked to k x running speed"),
    classes: Path | None = typer.Option(
        None, help="classes.json (reference classes with f_hz and zeta features) to draw at 3 sigma"),
    title: str | None = typer.Option(None),
) -> None:
    """Pole map: z-plane with the unit circle and the (f, zeta) plane, each pole's own ellipse."""
    from service.plots import save
    from service.plots.poles import PoleFileError, PoleGroup, flatten_poles, groups_from_doc, plot_pole_map, read_pole_json

    if label and len(label) != len(input):
        _fail(f"{len(label)} labels for {len(input)} inputs")
    try:
        docs = [read_pole_json(p) for p in input]
        if len(docs) == 1:
            groups = groups_from_doc(docs[0], by=group_by, include_harmonics=harmonics)
        else:
            groups = [PoleGroup(label[i] if label else input[i].stem, flatten_poles(d, include_harmonics=harmonics))
                      for i, d in enumerate(docs)]
        regions = []
        if classes is not None:
            from service.alarms.classes import load_classes
            from service.plots.poles import ClassRegion

            if not classes.is_file():
                _fail(f"classes file {classes} does not exist")
            regions = [ClassRegion.from_reference_class(c.model_dump(), colour=col)
                       for c, col in zip(load_classes(classes), ("#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f") * 20)]
        fig = plot_pole_map(groups, sigma=sigma, classes=regions, title=title)
    except (PoleFileError, ValueError) as exc:
        _fail(str(exc))
    typer.echo(str(save(fig, out)))


@plot_app.command("campbell")
def campbell_cmd(
    out: Path = typer.Option(..., "--out", "-o"),
    input: list[Path] = typer.Option([], "--input", "-i", help="pole JSON files; identified f vs speed as points"),
    label: list[str] = typer.Option([], help="one label per --input"),
    model: str | None = typer.Option(None, help="rotor model rig (e.g. seed-a) for model curves, from service.physics"),
    rpm_max: float = typer.Option(7000.0, help="speed range of the diagram [rpm]"),
    harmonics: bool = typer.Option(False, help="include poles flagged as harmonics (1X, 2X ...)"),
) -> None:
    """Campbell diagram: identified (and, with --model, modelled) natural frequencies vs speed."""
    from service.plots import save
    from service.plots.campbell import plot_campbell
    from service.plots.poles import PoleFileError, flatten_poles, read_pole_json

    measured = {}
    try:
        for i, p in enumerate(input):
            measured[label[i] if i < len(label) else p.stem] = flatten_poles(read_pole_json(p), include_harmonics=harmonics)
    except PoleFileError as exc:
        _fail(str(exc))
    kw = {}
    if model is not None:
        from service.plots.figures import model_campbell

        try:
            kw = model_campbell(model, rpm_max)
        except (ImportError, ValueError) as exc:
            _fail(f"model Campbell for {model!r} is not available: {exc}")
    try:
        fig = plot_campbell(measured=measured, rpm_max=rpm_max, **kw)
    except ValueError as exc:
        _fail(str(exc))
    typer.echo(str(save(fig, out)))


@plot_app.command("waterfall")
def waterfall_cmd(
    input: Path = typer.Option(..., "--input", "-i", help="recording: csv, npz, parquet, wav, tdms"),
    out: Path = typer.Option(..., "--out", "-o"),
    x: str = typer.Option("x", help="column of the horizontal displacement [m]"),
    y: str = typer.Option("y", help="column of the vertical displacement [m] (used with --complex)"),
    speed_col: str | None = typer.Option("speed_rpm", help="column with the running speed [rpm]; '' to plot vs time"),
    complex_: bool = typer.Option(False, "--complex", help="spectrum of x + j y: forward/backward whirl"),
    fs: float | None = typer.Option(None, help="sampling frequency [Hz] when the file does not say"),
    nperseg: int = typer.Option(512, help="samples per spectrum"),
    fmax: float | None = typer.Option(None, help="highest frequency shown [Hz]"),
) -> None:
    """Spectrum vs running speed (or vs time when there is no speed column)."""
    from service.plots import save
    from service.plots.waterfall import plot_waterfall, spectrum_vs_speed

    speed_col = speed_col or None
    cols, rate = _read_record(input, x, y if complex_ else "", None, fs)
    if speed_col and speed_col not in cols:
        typer.echo(f"note: no column {speed_col!r}; plotting against time", err=True)
        speed_col = None
    sig = cols[x] + 1j * cols[y] if complex_ else cols[x]
    try:
        wf = spectrum_vs_speed(sig, rate, cols[speed_col] if speed_col else None, nperseg=nperseg)
        fig = plot_waterfall(wf, against="speed" if speed_col else "time", fmax=fmax, title=f"waterfall of {input.name}")
    except ValueError as exc:
        _fail(str(exc))
    typer.echo(str(save(fig, out)))


@plot_app.command("orbit")
def orbit_cmd(
    input: Path = typer.Option(..., "--input", "-i"),
    out: Path = typer.Option(..., "--out", "-o"),
    x: str = typer.Option("x"),
    y: str = typer.Option("y"),
    start: float = typer.Option(0.0, help="start time [s]"),
    duration: float = typer.Option(0.25, help="length shown [s]"),
    fs: float | None = typer.Option(None),
) -> None:
    """Shaft centre orbit (x, y) over a stretch of a recording."""
    from service.plots import save
    from service.plots.orbit import plot_orbit

    cols, rate = _read_record(input, x, y, None, fs)
    i0, i1 = int(start * rate), int((start + duration) * rate)
    if i0 < 0 or i1 > len(cols[x]) or i1 - i0 < 2:
        _fail(f"{start} s + {duration} s is outside the record of {len(cols[x]) / rate:.3f} s")
    try:
        fig = plot_orbit(cols[x][i0:i1], cols[y][i0:i1], title=f"orbit, {input.name}, {start:g}-{start + duration:g} s")
    except ValueError as exc:
        _fail(str(exc))
    typer.echo(str(save(fig, out)))


@plot_app.command("figures")
def figures_cmd(
    out: Path = typer.Option(Path("docs/figures"), "--out", "-o", help="output folder"),
    only: list[str] = typer.Option([], "--only", help="make only this figure (repeatable); default: all"),
) -> None:
    """The seed paper's figures regenerated from the rotor model through the identifier (`make figures`)."""
    from polewatch.progress import track
    from service.plots.figures import make_figures

    try:
        paths = make_figures(out, list(only) or None, each=lambda names: track(names, "figures"))
    except ValueError as exc:
        _fail(str(exc))
    for p in paths:
        typer.echo(str(p))


def register(app: typer.Typer) -> None:
    app.add_typer(plot_app, name="plot")
