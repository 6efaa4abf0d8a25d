"""Figures and an HTML/markdown report of a Bode diagnosis (:func:`diagnose_bode` dict).

plot_bode: amplitude and phase vs speed, and the polar plot, of the measured 1X (fit and held-out
bands marked), the nominal, calibrated and extended models and the modal fit (matplotlib, Agg).
"""
from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np

__all__ = ["plot_bode", "write_bode_report"]


def _c(d):
    return None if d is None else np.asarray(d["re"]) + 1j * np.asarray(d["im"])


def _deg(H):
    """Phase in [-360, 0) deg: continuous through a resonance that starts near -90 deg."""
    return np.degrees(np.angle(H)) % 360 - 360


def plot_bode(result: dict, path, title: str = "") -> Path:
    """Write the Bode + polar figure of ``result`` to ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    b = result["bode"]
    rpm = np.asarray(b["rpm"])
    fitb = np.asarray(b["fit_band"], bool)
    meas = _c(b["measured"])
    series = [("nominal", _c(b["nominal"]), "C0--"), ("calibrated", _c(b["calibrated"]), "C1-"),
              ("modal fit", _c(b["modal_fit"]), "C3:")]
    if b.get("extended") is not None:
        series.append((f"extended ({result['cause']})", _c(b["extended"]), "C2-"))
    elif b.get("candidates"):
        # no cause named: show the best candidate anyway, labelled as not named
        best = max((c for c in result["candidates"] if c["applicable"] and c["cause"] in b["candidates"]),
                   key=lambda c: c["gain"])
        series.append((f"best candidate {best['cause']} (not named, gain {best['gain']:+.2f})",
                       _c(b["candidates"][best["cause"]]), "C2-."))
    fig = plt.figure(figsize=(12, 6.5))
    a1 = fig.add_subplot(2, 2, 1)
    a2 = fig.add_subplot(2, 2, 3, sharex=a1)
    a3 = fig.add_subplot(1, 2, 2)
    for m, lab in ((fitb, "measured (fit bands)"), (~fitb, "measured (held out)")):
        st = "k." if lab.endswith("bands)") else "o"
        kw = {"ms": 3} if st == "k." else {"ms": 3, "mfc": "none", "mec": "0.5"}
        a1.plot(rpm[m], np.abs(meas[m]), st, label=lab, **kw)
        a2.plot(rpm[m], _deg(meas[m]), st, **kw)
        a3.plot(meas[m].real, meas[m].imag, st, **kw)
    for lab, H, st in series:
        a1.plot(rpm, np.abs(H), st, label=lab)
        a2.plot(rpm, _deg(H), st)
        a3.plot(H.real, H.imag, st)
    a1.set_ylabel("1X amplitude [um pk]")
    a1.legend(fontsize=8)
    a2.set_ylabel("1X phase [deg], -360..0")
    a2.set_xlabel("speed [rpm]")
    a3.set_aspect("equal", "datalim")
    a3.set_xlabel("Re 1X [um]")
    a3.set_ylabel("Im 1X [um]")
    a3.set_title("polar")
    fig.suptitle(title or f"1X Bode, rig {result['info']['rig']}: cause {result['cause']}")
    fig.tight_layout()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=90)
    plt.close(fig)
    return p


def write_bode_report(result: dict, path) -> Path:
    """Markdown (``.md``) or HTML report with the Bode figure beside it."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    png = plot_bode(result, p.with_name(p.stem + "_bode.png"))
    modes = result["modes"]["modes"]
    rows = [(f"{m['rpm']:.1f}", f"{m['rpm_ci'][0]:.1f} - {m['rpm_ci'][1]:.1f}", f"{m['zeta']:.4f}",
             f"{m['zeta_ci'][0]:.4f} - {m['zeta_ci'][1]:.4f}") for m in modes]
    cands = [(c["cause"], "yes" if c["applicable"] else "no",
              "" if c["heldout_error_after"] is None else f"{c['heldout_error_after']:.3f}", f"{c['gain']:+.3f}")
             for c in result["candidates"]]
    if p.suffix.lower() == ".html":
        def table(head, body):
            h = "".join(f"<th>{html.escape(x)}</th>" for x in head)
            b = "".join("<tr>" + "".join(f"<td>{html.escape(str(x))}</td>" for x in r) + "</tr>" for r in body)
            return f"<table border=1 cellpadding=3><tr>{h}</tr>{b}</table>"
        doc = ("<!doctype html><html><head><meta charset='utf-8'><title>Bode diagnosis</title></head><body>"
               f"<h1>Bode diagnosis: cause {html.escape(result['cause'])}, gain {result['gain']:.2f}</h1>"
               f"<p>{html.escape(result['explanation'])}</p>"
               "<h2>Identified poles</h2>" + table(["rpm", "CI rpm", "zeta", "CI zeta"], rows)
               + "<h2>Candidates (held-out error, um RMS)</h2>" + table(["cause", "applicable", "after", "gain"], cands)
               + f"<p><img src='{png.name}'></p><h2>JSON</h2><pre>"
               + html.escape(json.dumps({k: v for k, v in result.items() if k != 'bode'}, indent=1)) + "</pre></body></html>")
    else:
        doc = "\n".join([f"# Bode diagnosis: cause {result['cause']}, gain {result['gain']:.2f}", "", result["explanation"], "",
                         "| rpm | CI rpm | zeta | CI zeta |", "|---|---|---|---|"] + ["| " + " | ".join(r) + " |" for r in rows]
                        + ["", "| cause | applicable | held-out after [um] | gain |", "|---|---|---|---|"]
                        + ["| " + " | ".join(r) + " |" for r in cands] + ["", f"![Bode]({png.name})", ""])
    p.write_text(doc)
    return p
