"""`polewatch campbell`: eigenvalues of the linearised rotor vs speed.

    polewatch campbell --rig seed-a|PATH --rpm-max 7000 [--n-speeds 29] [--n-modes 8]
                       [--fault NAME:param=value,...]... --json OUT.json

JSON: ``speed_rpm``, ``freq_hz`` (damped natural frequencies), ``zeta``, ``whirl`` (forward |
backward), ``real_per_s``, ``x_share`` (per speed and mode), ``units``, ``rig``.
"""
from __future__ import annotations

import json
from pathlib import Path

import typer

__all__ = ["register"]


def register(app: typer.Typer) -> None:
    @app.command("campbell")
    def campbell_cmd(
        rig: str = typer.Option("seed-a", "--rig", help="shipped rig (seed-a, seed-b) or a TOML file"),
        rpm_max: float = typer.Option(7000.0, "--rpm-max", help="top speed [rpm]"),
        n_speeds: int = typer.Option(29, "--n-speeds", help="number of speeds from 0 to rpm-max"),
        n_modes: int = typer.Option(8, "--n-modes", help="lowest modes to report"),
        fault: list[str] = typer.Option([], "--fault", help="NAME:param=value,... (repeatable)"),
        out: Path = typer.Option(None, "--json", help="output JSON file (default: stdout)"),
    ) -> None:
        """Campbell diagram: damped natural frequencies, damping ratios, forward/backward whirl."""
        from service.physics import campbell

        try:
            c = campbell(rig, rpm_max=rpm_max, n_speeds=n_speeds, n_modes=n_modes, faults=fault)
        except ValueError as e:
            typer.echo(f"polewatch campbell: {e}", err=True)
            raise typer.Exit(2) from None
        d = c.to_dict()
        d["rig"] = str(rig)
        text = json.dumps(d)
        if out is None:
            typer.echo(text)
        else:
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_text(text)
            typer.echo(json.dumps({"out": str(out), "speeds": len(c.speed_rpm), "modes": n_modes}))
