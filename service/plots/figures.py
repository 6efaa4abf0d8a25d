"""The seed paper's figures regenerated from simulation: ``make figures`` -> ``docs/figures/``.

    polewatch plot figures [--out docs/figures] [--only NAME ...]

Every figure is produced by the project's own chain: the physics engineer's rotor model
(:func:`service.physics.simulate_run`, :func:`service.physics.campbell`) makes the run, the
identification engineer's :func:`service.ident.identify_window` estimates the poles per window, and
:mod:`service.plots` draws them with each pole's own 3-sigma ellipse. Nothing is tuned to the
paper's numbers; where the model differs from the seed's measurement the figure shows it.

    setup_a_looseness.png   Setup A, reference vs looseness: pole maps (seed Figs. 7-8)
    setup_b_preload.png     Setup B, reference vs 10 N vertical preload (seed Fig. 9)
    startup_waterfall.png   spectrum of x + j y vs speed during a Setup B startup (seed Fig. 5)
    campbell.png            model Campbell diagram with the identified poles of a startup
    figures.json            mean and median f and zeta per condition and probe of the pole maps
"""
from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from service.plots.common import GROUP_COLOURS, new_figure, save

if TYPE_CHECKING:
    from service.plots.poles import ClassRegion

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_OUT = ROOT / "docs" / "figures"

# The seed's identification conditions (Tables 1-2): startup 0 -> 7000 rpm in 140 s, analysed
# 10-90 s, phase-marker input (ARX with 1X and 2X regressors), fs 512 Hz. The seed fitted AR(2)
# to its rig; the model's probe sees more than one mode (and AR(2) puts zeta near 0.17 where the model
# has 0.007), so the order is over-chosen by MDL and the least-damped mode is the one drawn.
FS = 512.0
RPM_MAX = 7000.0
RAMP_S = 140.0
T_ANALYSE = (10.0, 90.0)
WINDOW = 1024  # 2 s per estimate: sd(zeta)/zeta ~ 1/sqrt(2 pi zeta n_cycles) stays readable
HARMONICS = 2


@dataclass(frozen=True)
class Condition:
    label: str
    rig: str
    faults: tuple[str, ...] = ()
    seed: int = 1


SETUP_A = (Condition("reference", "seed-a", (), 11), Condition("looseness", "seed-a", ("looseness",), 12))
SETUP_B = (Condition("reference", "seed-b", (), 21),
           Condition("preload 10 N (y)", "seed-b", ("preload:force=10,direction=y",), 22))


def simulate(cond: Condition, duration: float = T_ANALYSE[1]):
    """A startup of ``cond`` up to ``duration`` s (same ramp as the seed: 7000 rpm in 140 s)."""
    from service.physics import SpeedProfile, simulate_run

    prof = SpeedProfile.named("startup", RPM_MAX, RAMP_S)
    return simulate_run(cond.rig, prof, duration=duration, fs=FS, faults=cond.faults, seed=cond.seed)


def identify_record(rec, *, t_range: tuple[float, float] = T_ANALYSE, window: int = WINDOW,
                    harmonics: int = HARMONICS, order: int | str = "auto", first_mode_only: bool = True) -> dict:
    """Pole document (the ``polewatch identify`` JSON format) of a record, one fresh estimate per
    ``window`` samples and channel (x, y), so the scatter between windows is the real scatter.
    ``first_mode_only``: keep the least-damped pole in the analysis band ``BAND_HZ`` that is not
    locked to running speed (the structural mode; an over-ordered model also fits heavily damped
    noise-shaping poles, and the second bending mode lies above the band)."""
    from service.ident import IdentConfig, identify_window

    cfg = IdentConfig(order=order, harmonics=harmonics)
    fs = float(rec.fs)
    i0, i1 = int(t_range[0] * fs), min(int(t_range[1] * fs), len(rec.x))
    windows = []
    for a in range(i0, i1 - window + 1, window):
        sl = slice(a, a + window)
        est, _ = identify_window(np.vstack([rec.x[sl], rec.y[sl]]), fs, angle=rec.angle[sl], config=cfg)
        for ch, e in zip(("x", "y"), est):
            windows.append({
                "t0": float(rec.t[a]), "t1": float(rec.t[a + window - 1] + 1 / fs),
                "speed_rpm": float(np.mean(rec.speed_rpm[sl])), "channel": ch,
                "quality": [] if e.ok else [e.reason or "not ok"],
                "poles": _keep(e.poles, first_mode_only) if e.ok else [],
            })
    return {"fs": fs, "windows": windows}


BAND_HZ = (5.0, 100.0)  # analysis band of the first bending mode (the seed's pole maps), below 1X at 7000 rpm


def _keep(poles, first_mode_only: bool) -> list[dict]:
    if not first_mode_only:
        return [p.model_dump() for p in poles]
    modes = [p for p in poles if not p.harmonic and BAND_HZ[0] < p.f_hz < BAND_HZ[1]]
    return [min(modes, key=lambda p: p.zeta).model_dump()] if modes else []


def _pole_map_by_channel(docs: dict[str, dict], title: str):
    """2 x 2: rows horizontal (x) / vertical (y) probe; columns z-plane / (f, zeta) plane."""
    from service.plots.poles import PoleGroup, draw_fz_plane, draw_z_plane, flatten_poles

    fig, axes = new_figure(2, 2, (11.0, 9.0))
    for row, (ch, name) in enumerate((("x", "horizontal"), ("y", "vertical"))):
        groups = [PoleGroup(label, flatten_poles(doc, channel=ch), GROUP_COLOURS[i])
                  for i, (label, doc) in enumerate(docs.items())]
        draw_z_plane(axes[2 * row], groups, 3.0)
        draw_fz_plane(axes[2 * row + 1], groups, 3.0, classes=[class_region(g) for g in groups if len(g.poles) >= 6])
        axes[2 * row].set_title(f"{name} probe: z-plane, 3-sigma ellipses")
        axes[2 * row + 1].set_title(f"{name} probe: (f, zeta), 3-sigma ellipses")
        axes[2 * row].legend(fontsize=7)
        axes[2 * row + 1].legend(fontsize=7)
    fig.suptitle(title)
    return fig


def class_region(group) -> ClassRegion:
    """The condition's class (seed Fig. 3): one Gaussian over (f, zeta) fitted to its poles by the
    alarm engine's :func:`service.alarms.classes.learn_classes`, drawn at 3 sigma."""
    from service.alarms.classes import learn_classes
    from service.plots.poles import ClassRegion

    x = np.array([[p["f_hz"], p["zeta"]] for p in group.poles])
    (rc,) = learn_classes(x, ["f_hz", "zeta"], names=[f"{group.label} class"])
    return ClassRegion.from_reference_class(rc.model_dump(), colour=group.colour)


def summarise(doc: dict) -> dict:
    """Per channel: count, mean and median of f [Hz] and zeta [-] of the non-harmonic poles."""
    from service.plots.poles import flatten_poles

    out = {}
    for ch in ("x", "y"):
        ps = flatten_poles(doc, channel=ch)
        f = np.array([p["f_hz"] for p in ps])
        z = np.array([p["zeta"] for p in ps])
        out[ch] = {"n": len(ps), "f_mean_hz": round(float(f.mean()), 3) if len(f) else None,
                   "f_median_hz": round(float(np.median(f)), 3) if len(f) else None,
                   "zeta_mean": round(float(z.mean()), 4) if len(z) else None,
                   "zeta_median": round(float(np.median(z)), 4) if len(z) else None}
    return out


SUMMARY: dict = {}  # filled by the figures that identify poles; written to figures.json


def fig_setup(conditions, title: str, out: Path) -> Path:
    docs = {c.label: identify_record(simulate(c)) for c in conditions}
    SUMMARY[out.stem] = {c.label: {"rig": c.rig, "faults": list(c.faults), "seed": c.seed, **summarise(docs[c.label])}
                         for c in conditions}
    return save(_pole_map_by_channel(docs, title), out)


def fig_waterfall(out: Path) -> Path:
    from service.plots.waterfall import plot_waterfall, spectrum_vs_speed

    rec = simulate(SETUP_B[0], duration=RAMP_S)
    wf = spectrum_vs_speed(rec.x + 1j * rec.y, rec.fs, rec.speed_rpm, nperseg=1024, overlap=0.5)
    fig = plot_waterfall(wf, fmax=150.0, title="Setup B startup (model): spectrum of x + j y vs speed")
    return save(fig, out)


def model_campbell(rig: str, rpm_max: float = RPM_MAX, n_speeds: int = 36, f_max: float = 200.0) -> dict:
    """Keyword arguments of :func:`service.plots.campbell.plot_campbell` for the model's forward
    and backward whirl modes below ``f_max`` [Hz]."""
    from service.physics import campbell

    # start just above standstill: at 0 rpm forward and backward whirl are degenerate and the
    # whirl direction of a mode is not defined
    cb = campbell(rig, np.linspace(rpm_max / n_speeds, rpm_max, n_speeds), n_modes=8)
    curves, labels = [], []
    for whirl, tag in (("forward", "FW"), ("backward", "BW")):
        for k in range(4):
            f = cb.mode(k, whirl)
            if np.all(np.isnan(f)) or np.nanmin(f) > f_max:
                continue
            curves.append(f)
            labels.append(f"model mode {k + 1} {tag}")
    if not curves:
        raise ValueError(f"no model modes below {f_max} Hz for rig {rig!r}")
    return {"model_rpm": cb.speed_rpm, "model_f_hz": np.stack(curves, 1), "model_labels": labels, "f_max": f_max}


def fig_campbell(out: Path) -> Path:
    from service.plots.campbell import plot_campbell
    from service.plots.poles import flatten_poles

    rec = simulate(SETUP_A[0], duration=RAMP_S)
    doc = identify_record(rec, t_range=(2.0, RAMP_S))
    measured = {f"identified {ch}": flatten_poles(doc, channel=ch) for ch in ("x", "y")}
    fig = plot_campbell(measured=measured, rpm_max=RPM_MAX, title="Setup A: model Campbell diagram and identified poles",
                        **model_campbell("seed-a"))
    return save(fig, out)


_METHOD = "ARX (MDL order)+1X/2X, least-damped mode, 2 s windows, 10-90 s"

FIGURES = {
    "setup_a_looseness": lambda out: fig_setup(SETUP_A, "Setup A (model): reference vs looseness, " + _METHOD, out),
    "setup_b_preload": lambda out: fig_setup(SETUP_B, "Setup B (model): reference vs 10 N vertical preload, " + _METHOD, out),
    "startup_waterfall": fig_waterfall,
    "campbell": fig_campbell,
}


def make_figures(out_dir: str | Path = DEFAULT_OUT, only: list[str] | None = None,
                 each: Callable[[list[str]], Iterable[str]] = iter) -> list[Path]:
    """Write the figures (all, or those named in ``only``) as PNG into ``out_dir``; return the paths.
    ``each`` wraps the list of names being made (the CLI passes a progress display)."""
    names = only or list(FIGURES)
    unknown = [n for n in names if n not in FIGURES]
    if unknown:
        raise ValueError(f"unknown figure(s) {unknown}; known: {', '.join(FIGURES)}")
    out_dir = Path(out_dir)
    paths = [FIGURES[n](out_dir / f"{n}.png") for n in each(names)]
    if SUMMARY:
        import json

        summary_path = out_dir / "figures.json"
        old = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
        old.update(SUMMARY)
        summary_path.write_text(json.dumps(old, indent=1) + "\n")
    return paths

