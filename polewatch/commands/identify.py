"""`polewatch identify`: AR/ARX poles with confidence ellipses, window by window, from a record file.

    polewatch identify --input FILE [--x x --y y --key key --units m] --window 512 --hop 512
                       --order 2|auto --harmonics K --forgetting LAMBDA --sigma 3 --json OUT.json

Input: CSV (header row), NPZ or Parquet with a uniform time column ``t`` [s], displacement columns
and optionally a once-per-turn pulse column ``key``. Without a key column: plain AR, no harmonics,
and a warning. Output JSON: ``{"fs", "windows": [{"t0", "t1", "speed_rpm", "channel", "quality",
"ok", "reason", "failure", "order", "poles": [{"mode", "f_hz", "zeta", "re", "im", "f_sd", "zeta_sd",
"harmonic", "cov_z", "cov_fz"}]}], "warnings"}``; non-finite numbers are written as null.

With ``--forgetting 1`` (the default) every window is identified on its own (the seed's windowed
AR); with a forgetting factor < 1 the statistics are carried across the record (recursive
estimate, effective memory about 1/(1-lambda) samples) and reported at every hop.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import typer

__all__ = ["register", "identify_record"]


def _clean(v):
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, (list, tuple)):
        return [_clean(u) for u in v]
    if isinstance(v, dict):
        return {k: _clean(u) for k, u in v.items()}
    if isinstance(v, (np.floating,)):
        return _clean(float(v))
    if isinstance(v, (np.integer,)):
        return int(v)
    return v


def identify_record(cols: dict, *, x: str = "x", y: str = "y", key: str = "key", units: str = "m",
                    window: int = 512, hop: int = 512, order: int | str = 2, harmonics: int = 2,
                    forgetting: float = 1.0, sigma: float = 3.0, whirl: bool = False,
                    criterion: str = "mdl", max_order: int = 16, harmonic_lags: int = 0) -> dict:
    """Identify a record given as columns (see :func:`service.ident.io.read_record`); returns the
    OUT.json document. Raises RecordError / ValueError for unusable input."""
    from service.ident import Failure, IdentConfig, identify_window
    from service.ident.angle import keyphasor_angle, window_flags
    from service.ident.io import RecordError, record_fs, to_metres

    warnings: list[str] = []
    if "t" not in cols:
        raise RecordError("no time column 't'")
    fs = record_fs(cols["t"])
    t = cols["t"]
    names = [c for c in (x, y) if c and c in cols]
    missing = [c for c in (x, y) if c and c not in cols]
    if not names:
        raise RecordError(f"none of the displacement columns {[x, y]} is in the record "
                          f"(columns: {sorted(cols)})")
    if missing:
        warnings.append(f"column(s) {missing} not in the record; identifying {names} only")
    if window < 1 or hop < 1:
        raise ValueError("window and hop must be >= 1")
    data = np.stack([to_metres(cols[c], units) for c in names])
    chan = list(names)
    if whirl and len(names) == 2:
        data_c = (data[0] + 1j * data[1])[None, :]
    else:
        data_c = None
        if whirl:
            warnings.append("--whirl needs both x and y columns; skipped")
    kp = None
    if key and key in cols:
        kp = keyphasor_angle(cols[key], fs)
        if "no_keyphasor" in kp.flags:
            warnings.append(f"key column {key!r} has fewer than two rising edges: plain AR, no harmonics")
            kp = None
        else:
            if kp.missing:
                warnings.append(f"{kp.missing} missing keyphasor pulse(s) filled in")
            if kp.extra:
                warnings.append(f"{kp.extra} extra keyphasor pulse(s) dropped")
    else:
        warnings.append(f"no key column {key!r}: plain AR without harmonic regressors")
    K = harmonics if kp is not None else 0
    cfg = IdentConfig(order=order, harmonics=K, forgetting=forgetting, sigma=sigma,
                      criterion=criterion, max_order=max_order, harmonic_lags=harmonic_lags if K else 0)
    n = data.shape[1]
    starts = list(range(0, n - window + 1, hop)) if n >= window else [0]
    recursive = forgetting < 1.0
    out_windows = []
    state = state_c = None
    prev_end = 0
    for s0 in starts:
        s1 = min(s0 + window, n)
        if recursive and state is not None and s0 <= prev_end:
            a, contiguous = prev_end, True      # only the samples the state has not seen
        else:
            a, contiguous = s0, not recursive
        seg = slice(a, s1)
        ang = kp.angle[seg] if kp is not None else None
        qflags = window_flags(kp, s0, s1) if kp is not None else []
        if K and ang is not None and not np.isfinite(ang).any():
            ang = None
        est, st_new = identify_window(data[:, seg], fs, angle=ang, config=cfg, state=state,
                                      contiguous=contiguous, restart=not recursive)
        state = st_new
        results = list(zip(chan, est))
        if data_c is not None:
            est_c, state_c_new = identify_window(data_c[:, seg], fs, angle=ang, config=cfg,
                                                 state=state_c, contiguous=contiguous,
                                                 restart=not recursive)
            state_c = state_c_new
            results.append(("xy", est_c[0]))
        prev_end = s1
        speed = float(np.nanmean(kp.speed_rpm[s0:s1])) if kp is not None and np.isfinite(kp.speed_rpm[s0:s1]).any() else None
        for name, e in results:
            q = list(qflags)
            if e.failure in (Failure.non_finite, Failure.non_finite_statistics):
                q.append("nan")
            elif e.failure is Failure.flat_line:
                q.append("flatline")
            out_windows.append({
                "t0": float(t[s0]), "t1": float(t[s1 - 1]), "speed_rpm": speed, "channel": name,
                "quality": q, "ok": bool(e.ok), "reason": e.reason,
                "failure": e.failure.value if e.failure else None, "order": int(e.order),
                "poles": [p.model_dump() for p in e.poles],
            })
    return _clean({"fs": fs, "windows": out_windows, "warnings": warnings,
                   "config": {"window": window, "hop": hop, "order": order, "harmonics": K,
                              "forgetting": forgetting, "sigma": sigma, "units": units}})


def register(app: typer.Typer) -> None:
    @app.command("identify")
    def identify(
        input: Path = typer.Option(..., "--input", help="record: CSV (header row), NPZ or Parquet"),
        x: str = typer.Option("x", "--x", help="column of the x displacement"),
        y: str = typer.Option("y", "--y", help="column of the y displacement ('' for none)"),
        key: str = typer.Option("key", "--key", help="column of the once-per-turn pulse train"),
        units: str = typer.Option("m", "--units", help="displacement unit in the file: m, mm, um, mil"),
        window: int = typer.Option(512, "--window", help="samples per window"),
        hop: int = typer.Option(512, "--hop", help="samples between window starts"),
        order: str = typer.Option("2", "--order", help="AR order p, or 'auto' (MDL over 1..--max-order)"),
        harmonics: int = typer.Option(2, "--harmonics", help="K harmonic regressor pairs (needs key)"),
        forgetting: float = typer.Option(1.0, "--forgetting", help="lambda per sample; 1 = independent windows"),
        sigma: float = typer.Option(3.0, "--sigma", help="ellipse size in standard deviations"),
        criterion: str = typer.Option("mdl", "--criterion", help="order criterion: mdl, aic, aicc"),
        max_order: int = typer.Option(16, "--max-order", help="largest order for --order auto"),
        whirl: bool = typer.Option(False, "--whirl", help="also identify the complex x + jy signal"),
        harmonic_lags: int = typer.Option(0, "--harmonic-lags",
                                          help="lagged harmonic regressors (additive runout during speed changes)"),
        json_out: Path = typer.Option(None, "--json", help="write the result here (default: stdout)"),
    ) -> None:
        """AR/ARX poles with confidence ellipses, window by window."""
        from service.ident.io import RecordError, read_record

        try:
            ordv: int | str = "auto" if order.strip().lower() == "auto" else int(order)
        except ValueError:
            typer.echo(f"error: --order must be an integer or 'auto', got {order!r}", err=True)
            raise typer.Exit(2) from None
        try:
            cols = read_record(input)
            doc = identify_record(cols, x=x, y=y, key=key, units=units, window=window, hop=hop,
                                  order=ordv, harmonics=harmonics, forgetting=forgetting, sigma=sigma,
                                  whirl=whirl, criterion=criterion, max_order=max_order,
                                  harmonic_lags=harmonic_lags)
        except (RecordError, ValueError) as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from None
        for w in doc["warnings"]:
            typer.echo(f"warning: {w}", err=True)
        text = json.dumps(doc, allow_nan=False)
        if json_out is None:
            sys.stdout.write(text + "\n")
        else:
            json_out.write_text(text)
            n_ok = sum(1 for w in doc["windows"] if w["ok"])
            typer.echo(f"{len(doc['windows'])} window results ({n_ok} ok) -> {json_out}", err=True)
