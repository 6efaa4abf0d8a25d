"""Readable report of a diagnosis: markdown (or HTML) with PNG plots beside it.

Plots (matplotlib, Agg): measured vs nominal vs calibrated vs extended poles vs speed per
direction; Bode (1X amplitude and phase vs speed) per direction; 2X amplitude vs speed;
amplitude spectra of a few measured bands. For a poles-only diagnosis: a bar chart of the
measured, nominal, calibrated and candidate frequencies per direction.
"""
from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np

from schemas.optional import require

__all__ = ["write_report"]


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, dict):
        return ", ".join(f"{k} {_fmt(x)}" for k, x in v.items())
    return str(v)


def _plots_record(diag, stem: Path) -> list[tuple[str, str]]:
    matplotlib = require("matplotlib")

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = diag.meas
    series = [("measured", m, "k.", None), ("nominal", diag.nominal, "C0--", None),
              ("calibrated", diag.calibrated, "C1-", None)]
    if diag.extended is not None:
        series.append((f"extended ({diag.cause})", diag.extended, "C2-", None))
    rpm = m.omega * 60 / (2 * np.pi)
    out = []
    fig, ax = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    for d, name in enumerate(("x (horizontal)", "y (vertical)")):
        for label, F, style, _ in series:
            ax[0, d].plot(rpm, F.f[d], style, label=label, ms=4)
            ax[1, d].plot(rpm, F.zeta[d], style, label=label, ms=4)
        ax[0, d].set_title(f"dominant pole, {name}")
        ax[0, d].set_ylabel("f [Hz]")
        ax[1, d].set_ylabel("zeta [-]")
        ax[1, d].set_xlabel("speed [rpm]")
    ax[0, 0].legend(fontsize=8)
    fig.tight_layout()
    p = stem.with_name(stem.name + "_poles.png")
    fig.savefig(p, dpi=90)
    plt.close(fig)
    out.append(("Poles vs speed (measured vs simulated)", p.name))

    fig, ax = plt.subplots(3, 2, figsize=(11, 9), sharex=True)
    for d, name in enumerate(("x", "y")):
        for label, F, style, _ in series:
            ax[0, d].semilogy(rpm, np.abs(F.H[d, 0]) * 1e6, style, label=label, ms=4)
            ax[1, d].plot(rpm, np.degrees(np.unwrap(np.nan_to_num(np.angle(F.H[d, 0])))), style, ms=4)
            ax[2, d].semilogy(rpm, np.abs(F.H[d, 1]) * 1e6, style, ms=4)
        ax[0, d].set_title(f"Bode 1X, {name}")
        ax[0, d].set_ylabel("|1X| [um]")
        ax[1, d].set_ylabel("1X phase [deg]")
        ax[2, d].set_ylabel("|2X| [um]")
        ax[2, d].set_xlabel("speed [rpm]")
    ax[0, 0].legend(fontsize=8)
    fig.tight_layout()
    p = stem.with_name(stem.name + "_bode.png")
    fig.savefig(p, dpi=90)
    plt.close(fig)
    out.append(("Bode: 1X amplitude and phase, 2X amplitude vs speed", p.name))

    if m.spectra:
        fig, ax = plt.subplots(1, 2, figsize=(11, 4))
        for b, (fq, ax_, ay_) in sorted(m.spectra.items()):
            for d, a in enumerate((ax_, ay_)):
                ax[d].semilogy(fq, a * 1e6 + 1e-9, lw=0.8, label=f"{rpm[b]:.0f} rpm")
        for d, name in enumerate(("x", "y")):
            ax[d].set_title(f"measured amplitude spectra, {name}")
            ax[d].set_xlabel("frequency [Hz]")
            ax[d].set_ylabel("[um/sqrt(Hz)]")
        ax[0].legend(fontsize=7)
        fig.tight_layout()
        p = stem.with_name(stem.name + "_spectra.png")
        fig.savefig(p, dpi=90)
        plt.close(fig)
        out.append(("Spectra of measured bands (1X, 2X, subsynchronous content)", p.name))
    return out


def _plots_poles(result: dict, stem: Path) -> list[tuple[str, str]]:
    matplotlib = require("matplotlib")

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r = result["residuals_nominal"]
    bars = [("measured", r["measured_hz"]), ("nominal", r["nominal_hz"]), ("calibrated", result["calibration"]["f_hz"])]
    bars += [(c["cause"], c["predicted_hz"]) for c in result["candidates"]]
    fig, ax = plt.subplots(figsize=(9, 4))
    w = 0.8 / len(bars)
    for i, (label, v) in enumerate(bars):
        ax.bar(np.arange(2) + i * w, [v["horizontal"], v["vertical"]], w, label=label)
    ax.set_xticks(np.arange(2) + 0.4 - w / 2, ["horizontal", "vertical"])
    lo = min(min(v.values()) for _, v in bars)
    hi = max(max(v.values()) for _, v in bars)
    ax.set_ylim(lo - 1.0, hi + 1.0)
    ax.set_ylabel("first natural frequency [Hz]")
    ax.legend(fontsize=8)
    fig.tight_layout()
    p = stem.with_name(stem.name + "_poles.png")
    fig.savefig(p, dpi=90)
    plt.close(fig)
    return [("Measured vs simulated frequencies per direction", p.name)]


def _markdown(result: dict, figs: list[tuple[str, str]]) -> str:
    L = ["# PoleWatch diagnosis: model vs measurement", "",
         f"**Cause: `{result['cause']}`**, held-out gain {result['gain']:.2f}", "", result["explanation"], ""]
    fit = result.get("info", {}).get("fit")
    if fit and fit.get("residuals"):
        L += [f"## Absolute fit: largest held-out residuals of the {fit.get('residuals_of', 'calibrated')} model", "",
              f"Noise yardstick {fit['noise_yardstick_error']:.2f}; `none` needs the calibrated model within "
              f"{fit['explained_below']:.2f}, a named cause its candidate within {fit['candidate_explained_below']:.2f}.", "",
              "| feature | error | worst speed [rpm] | worst [sigma] | direction |", "|---|---|---|---|---|"]
        L += [f"| {r['feature']} | {r['error']:.2f} | {r['worst_speed_rpm']:.0f} | {r['worst_sigma']:+.1f} | {r['direction']} |"
              for r in fit["residuals"]]
        L.append("")
    L += ["## Residuals of the nominal model", "", "```json", json.dumps(result["residuals_nominal"], indent=1, default=float),
          "```", ""]
    L += ["## Baseline calibration", "", "| parameter | value |", "|---|---|"]
    L += [f"| {k} | {_fmt(v)} |" for k, v in result["calibration"].items()]
    L += ["", "## Candidate extensions (fitted on part of the data, scored on the rest)", "",
          "| cause | parameters | held-out error before | after | gain |", "|---|---|---|---|---|"]
    for c in sorted(result["candidates"], key=lambda c: -c["gain"]):
        L.append(f"| {c['cause']} | {_fmt(c['parameters'])} | {c['heldout_error_before']:.3f} | "
                 f"{c['heldout_error_after']:.3f} | {c['gain']:+.3f} |")
    L.append("")
    for title, name in figs:
        L += [f"## {title}", "", f"![{title}]({name})", ""]
    info = result.get("info", {})
    if info:
        L += ["## Method", "", "```json", json.dumps(info, indent=1, default=float), "```", ""]
    return "\n".join(L)


def write_report(result: dict, path: str | Path, diag=None) -> Path:
    """Write ``path`` (.md or .html) and its PNG figures next to it; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    stem = path.with_suffix("")
    if diag is not None and diag.meas is not None:
        figs = _plots_record(diag, stem)
    elif result.get("info", {}).get("mode") == "poles":
        figs = _plots_poles(result, stem)
    else:
        figs = []
    md = _markdown(result, figs)
    if path.suffix.lower() in (".html", ".htm"):
        body = []
        for line in md.splitlines():
            if line.startswith("!["):
                name = line[line.index("(") + 1:-1]
                body.append(f'<img src="{html.escape(name)}" style="max-width:100%">')
            else:
                body.append(html.escape(line))
        path.write_text("<!doctype html><meta charset=utf-8><title>PoleWatch diagnosis</title>"
                        "<pre style='white-space:pre-wrap;font-family:sans-serif'>" + "\n".join(body) + "</pre>")
    else:
        path.write_text(md)
    return path
