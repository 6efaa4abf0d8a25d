"""`polewatch balance`: two-plane unbalance per condition from 1X vectors (docs/rk4.md)."""
from __future__ import annotations

import json
import time
from pathlib import Path

import typer

DEFAULT_METHOD = "extended"  # best held-out figure in docs/rk4.md


def register(app: typer.Typer) -> None:
    @app.command("balance")
    def balance(
        vectors: Path = typer.Option(..., "--vectors",
                                     help="features CSV (columns of features_dev.csv; label columns may be empty)"),
        train: Path = typer.Option(..., "--train",
                                   help="labelled features CSV the coefficients and the noise covariance are fitted on"),
        rig: str = typer.Option("rk4", "--rig", help="shipped rig name or rig TOML path (two disks, [measurement] planes)"),
        bode: Path = typer.Option(None, "--bode", help="measured run-up (1X Bode CSV) or the JSON of `diagnose --bode`: "
                                                       "calibrates the extended model"),
        method: str = typer.Option(DEFAULT_METHOD, "--method", help="nominal | extended | empirical"),
        json_out: Path = typer.Option(..., "--json", help="write the estimates here"),
    ) -> None:
        """Unbalance (g mm, angle per disk, with sd) of every condition in --vectors, by influence
        coefficients from the nominal model, the extended model, or the labelled conditions."""
        from service.balance.data import read_conditions
        from service.balance.methods import estimate, fit_influence

        t0 = time.perf_counter()
        try:
            diag = None
            if bode is not None and method != "extended":
                typer.echo(f"note: --bode only calibrates the extended model; ignored for {method}", err=True)
            if bode is not None and method == "extended":
                if bode.suffix.lower() == ".json":
                    diag = json.loads(bode.read_text())
                    if diag.get("mode") != "bode":
                        raise ValueError(f"{bode}: not the JSON of `polewatch diagnose --bode`")
                else:
                    from service.diagnosis.bode.diagnose import diagnose_bode
                    from service.diagnosis.bode.io import read_bode

                    rpm, H, _ = read_bode(bode)
                    diag = diagnose_bode(rpm, H, rig, keep_curves=False)
            tr = read_conditions(train)
            inf = fit_influence(method, tr, rig, bode=diag)
            conds = read_conditions(vectors)
            est = estimate(inf, conds)
        except (ValueError, KeyError) as e:
            typer.echo(f"error: {e}", err=True)
            raise typer.Exit(2) from None
        keys = ("disk1_gmm", "disk1_angle_deg", "disk2_gmm", "disk2_angle_deg")
        out = {"method": method,
               "conditions": [dict({"condition_id": e["condition_id"]}, **{k: e[k] for k in keys}, sd=e["sd"]) for e in est]}
        json_out.parent.mkdir(parents=True, exist_ok=True)
        json_out.write_text(json.dumps(out, indent=1))
        typer.echo(f"{method}: {len(est)} conditions in {time.perf_counter() - t0:.2f} s -> {json_out}")
