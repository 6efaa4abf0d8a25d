"""`polewatch diagnose`: what the rig's model gets wrong on a measured run, the cause and the gain."""
from __future__ import annotations

import json
from pathlib import Path

import typer


def _probe_angles(text: str) -> tuple[float, float]:
    """'A1,A2' [deg] -> (A1, A2); a clear error otherwise."""
    parts = [p.strip() for p in text.split(",")]
    try:
        a1, a2 = (float(p) for p in parts)
    except ValueError:
        raise ValueError(f"--probe-angles: give two angles in degrees, e.g. 45,135 (got {text!r})") from None
    return a1, a2


def load_record(path: Path, units: str = "m") -> dict:
    """t [s], x, y [m], key of a record file whose x, y are in ``units`` (m|mm|um|mil).

    Refuses (ValueError naming the file) a record whose amplitude contradicts its units or whose
    time base is not uniform (:mod:`service.diagnosis.checks`); NaN gaps are kept for the diagnosis.
    """
    from service.diagnosis.checks import check_amplitude, check_time, gap_mask, to_metres
    from service.ident.io import read_record

    cols = read_record(path)
    missing = [c for c in ("t", "x", "y", "key") if c not in cols]
    if missing:
        raise ValueError(f"{path}: missing column(s) {missing} (need t [s], x, y [{units}], key)")
    rec = {c: cols[c] for c in ("t", "x", "y", "key")}
    rec["x"], rec["y"] = to_metres(rec["x"], units), to_metres(rec["y"], units)
    try:
        check_time(rec["t"])
        ok = ~gap_mask(rec["x"], rec["y"])
        check_amplitude(rec["x"][ok], rec["y"][ok], units)
    except ValueError as e:
        raise ValueError(f"{path.name}: {e}") from None
    return rec


def register(app: typer.Typer) -> None:
    @app.command("diagnose")
    def diagnose(
        measured: Path = typer.Option(None, "--measured", help="measured run: CSV/NPZ/Parquet with t [s], x, y [--units], key"),
        measured_poles: Path = typer.Option(None, "--measured-poles",
                                            help="measured poles CSV (condition, direction, f_hz), e.g. seed_poles.csv"),
        bode: Path = typer.Option(None, "--bode",
                                  help="measured 1X Bode CSV: rpm, amp_1x_um|amp_1x (mil)|amp_1x_m, phase_1x_deg"),
        rig: str = typer.Option("seed-a", "--rig", help="shipped rig name (seed-a, seed-b) or a rig TOML path"),
        reference: Path = typer.Option(None, "--reference", help="healthy run of the same machine (record mode)"),
        units: str = typer.Option("m", "--units", help="record mode: units of x, y in the file(s): m, mm, um or mil"),
        condition: str = typer.Option("reference", "--condition", help="poles mode: the condition to diagnose"),
        reference_condition: str = typer.Option(None, "--reference-condition",
                                                help="poles mode: healthy condition to calibrate on (e.g. reference)"),
        f_sd: float = typer.Option(0.1, "--f-sd", help="poles mode: standard deviation of a measured frequency [Hz]"),
        second_mode: bool = typer.Option(True, "--second-mode/--one-mode",
                                         help="record mode: the model also carries the rig's second bending pair's 1X "
                                              "(the default; --one-mode: the first mode only, docs/diagnosis.md)"),
        probe_angles: str = typer.Option("0,90", "--probe-angles",
                                         help="record mode: measuring directions of the x and y probes [deg from the "
                                              "machine's horizontal towards its vertical], e.g. 45,135 (API 670 +-45 deg)"),
        json_out: Path = typer.Option(..., "--json", help="write the result JSON here"),
        report: Path = typer.Option(None, "--report", help="write a report (.md or .html, PNG plots beside it)"),
    ) -> None:
        """Features of the measurement vs the nominal simulation, baseline calibration, catalog candidates
        fitted on alternate speed bands and scored on the others; names the cause only when the held-out
        gain is significant (else `none`)."""
        from polewatch.progress import working
        from service.diagnosis.report import write_report

        if sum(v is not None for v in (measured, measured_poles, bode)) != 1:
            typer.echo("error: give exactly one of --measured, --measured-poles or --bode", err=True)
            raise typer.Exit(2)
        diag = None
        try:
            if bode is not None:
                from service.diagnosis.bode.diagnose import diagnose_bode
                from service.diagnosis.bode.io import read_bode

                b_rpm, b_H, b_info = read_bode(bode)
                result = diagnose_bode(b_rpm, b_H, rig)
                result["info"]["input"] = b_info
            elif measured_poles is not None:
                from service.diagnosis.poles_mode import diagnose_poles

                result = diagnose_poles(measured_poles, rig, condition=condition, reference=reference_condition, f_sd=f_sd)
            else:
                from service.diagnosis.diagnose import diagnose_record

                angles = _probe_angles(probe_angles)
                rec = load_record(measured, units)
                ref = load_record(reference, units) if reference is not None else None
                with working(f"diagnosing {measured.name} against {rig}"):
                    diag = diagnose_record(rec["t"], rec["x"], rec["y"], rec["key"], rig, reference=ref,
                                           second_mode=second_mode, probe_angles_deg=angles)
                result = diag.to_dict()
        except ValueError as e:
            typer.echo(f"error: {e}", err=True)
            raise typer.Exit(2) from None
        json_out.parent.mkdir(parents=True, exist_ok=True)
        json_out.write_text(json.dumps(result, indent=1, default=_jsonable))
        if report is not None and bode is not None:
            from service.diagnosis.bode.report import write_bode_report

            write_bode_report(result, report)
        elif report is not None:
            write_report(json.loads(json_out.read_text()), report, diag)
        typer.echo(f"cause {result['cause']}  gain {result['gain']:.2f}")
        typer.echo(result["explanation"])


def _jsonable(v):
    import numpy as np

    if isinstance(v, complex):
        return {"re": v.real, "im": v.imag}
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(f"not JSON serialisable: {type(v).__name__}")
