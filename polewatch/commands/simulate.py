"""`polewatch simulate`: one run of the first-principle rotor model written as CSV.

    polewatch simulate --rig seed-a|PATH --profile startup|coastdown|steady --rpm-max 7000
                       --duration 140 --fs 512 [--fault NAME:param=value,...]... [--noise REL]
                       [--seed N] [--force-noise N] --out FILE.csv

Columns ``t`` [s], ``x``, ``y`` [m] (probe at the right bearing), ``key`` (once-per-turn pulse 0/1),
``speed_rpm`` [rpm]; ``polewatch identify`` reads it. Fault names, parameters and units: see
:mod:`service.physics.faults` (``polewatch simulate --list-faults``). Exit status 2 on bad input.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import NoReturn

import typer

__all__ = ["register"]


def _fail(msg: str) -> NoReturn:
    typer.echo(f"polewatch simulate: {msg}", err=True)
    raise typer.Exit(2)


def register(app: typer.Typer) -> None:
    @app.command("simulate")
    def simulate(
        rig: str = typer.Option("seed-a", "--rig", help="shipped rig (seed-a, seed-b) or a TOML file"),
        profile: str = typer.Option("startup", "--profile", help="startup | coastdown | steady"),
        rpm_max: float = typer.Option(7000.0, "--rpm-max", help="top speed [rpm]"),
        duration: float = typer.Option(140.0, "--duration", help="run length [s]"),
        fs: float = typer.Option(512.0, "--fs", help="output sampling frequency [Hz]"),
        fault: list[str] = typer.Option([], "--fault", help="NAME:param=value,... (repeatable)"),
        noise: float = typer.Option(0.0, "--noise", help="measurement noise sd relative to the channel RMS"),
        force_noise: float = typer.Option(None, "--force-noise", help="broadband force sd [N] (default: the rig's)"),
        seed: int = typer.Option(None, "--seed", help="random seed"),
        out: Path = typer.Option(None, "--out", help="output CSV file"),
        list_faults: bool = typer.Option(False, "--list-faults", help="print fault names, parameters and defaults"),
    ) -> None:
        """Simulate a startup, coastdown or steady run of the FE rotor-bearing model."""
        import numpy as np

        from polewatch.progress import working
        from service.physics import FAULT_DEFAULTS, fault_text, simulate_run

        if list_faults:
            typer.echo(json.dumps(FAULT_DEFAULTS, indent=1))  # None: derived (see service.physics.faults)
            return
        if out is None:
            _fail("--out FILE.csv is required")
        try:
            with working(f"simulating {duration:g} s of {rig} ({profile})"):
                rec = simulate_run(rig, profile, rpm_max=rpm_max, duration=duration, fs=fs, faults=fault, noise=noise, seed=seed,
                                   force_noise=force_noise)
        except ValueError as e:
            _fail(str(e))
        data = np.column_stack([rec.t, rec.x, rec.y, rec.key, rec.speed_rpm])
        out.parent.mkdir(parents=True, exist_ok=True)
        np.savetxt(out, data, delimiter=",", header="t,x,y,key,speed_rpm", comments="",
                   fmt=["%.9g", "%.9e", "%.9e", "%d", "%.6g"])
        typer.echo(json.dumps({"out": str(out), "rig": rec.rig, "samples": len(rec),
                               "faults": [fault_text(f) for f in rec.faults]}))
