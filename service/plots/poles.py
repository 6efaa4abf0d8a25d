"""Pole maps: the z-plane (with the unit circle) and the (f, zeta) plane, with confidence ellipses.

Every pole carries its own covariance (``cov_z`` of (Re z, Im z), ``cov_fz`` of (f [Hz], zeta)); its
``sigma``-ellipse is ``{x : (x - m)^T C^-1 (x - m) <= sigma^2}``, drawn by
:func:`service.ident.poles.ellipse`. In 2-D it holds ``1 - exp(-sigma^2/2)`` of the mass: 98.89 % at
sigma = 3 (the seed's "triple standard deviation"). Ellipses are never drawn at a fixed size.

Input is the pole JSON of ``polewatch identify``::

    {"fs": 512.0, "windows": [{"t0", "t1", "speed_rpm", "channel", "quality",
                               "poles": [{"mode", "f_hz", "zeta", "re", "im", "f_sd", "zeta_sd",
                                          "harmonic", "cov_z", "cov_fz"}]}]}
"""
from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from service.ident.poles import ellipse
from service.plots.common import GROUP_COLOURS, new_figure

POLE_KEYS = ("f_hz", "zeta", "re", "im", "cov_z", "cov_fz")


class PoleFileError(ValueError):
    """A pole document that cannot be drawn; the message names the problem."""


def validate_pole_doc(doc: object, where: str = "pole document") -> dict:
    """Check the shape of a pole JSON document; return it. Raises :class:`PoleFileError`."""
    if not isinstance(doc, Mapping):
        raise PoleFileError(f"{where}: top level must be an object with 'fs' and 'windows'")
    if "windows" not in doc or not isinstance(doc["windows"], list):
        raise PoleFileError(f"{where}: missing list 'windows'")
    fs = doc.get("fs")
    if not isinstance(fs, (int, float)) or not fs > 0:
        raise PoleFileError(f"{where}: 'fs' must be a positive number [Hz], got {fs!r}")
    for i, w in enumerate(doc["windows"]):
        if not isinstance(w, Mapping) or not isinstance(w.get("poles", []), list):
            raise PoleFileError(f"{where}: windows[{i}] must be an object with a list 'poles'")
        for j, p in enumerate(w.get("poles", [])):
            missing = [k for k in POLE_KEYS if k not in p]
            if missing:
                raise PoleFileError(f"{where}: windows[{i}].poles[{j}] lacks {', '.join(missing)}")
            for k in ("cov_z", "cov_fz"):
                if np.shape(p[k]) != (2, 2):
                    raise PoleFileError(f"{where}: windows[{i}].poles[{j}].{k} must be 2x2, got shape {np.shape(p[k])}")
    return dict(doc)


def read_pole_json(path: str | Path) -> dict:
    """Load and validate a pole JSON file written by ``polewatch identify``."""
    path = Path(path)
    if not path.is_file():
        raise PoleFileError(f"pole file {path} does not exist")
    try:
        doc = json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as exc:
        raise PoleFileError(f"{path}: not JSON: {exc}") from None
    return validate_pole_doc(doc, str(path))


def flatten_poles(doc: Mapping, *, include_harmonics: bool = False, channel: str | None = None,
                  ok_only: bool = True) -> list[dict]:
    """One dict per pole with its window's ``speed_rpm``, ``t0``, ``t1`` and ``channel`` copied in.

    Harmonic poles (locked to k x running speed: forced response, not a mode) and poles of windows
    with quality flags are left out unless asked for."""
    out = []
    for w in doc["windows"]:
        if channel is not None and w.get("channel") != channel:
            continue
        if ok_only and (w.get("quality") or w.get("ok") is False):
            continue
        for p in w.get("poles", []):
            if not include_harmonics and p.get("harmonic", 0):
                continue
            if any(p.get(k) is None for k in ("f_hz", "zeta", "re", "im")):
                continue  # `polewatch identify` writes non-finite numbers as null: nothing to draw
            q = dict(p)
            for k in ("speed_rpm", "t0", "t1", "channel"):
                q.setdefault(k, w.get(k))
            out.append(q)
    return out


@dataclass
class PoleGroup:
    """Poles drawn in one colour: a condition (reference, looseness, ...) or a channel."""

    label: str
    poles: list[dict]
    colour: str | None = None
    marker: str = "o"


@dataclass
class ClassRegion:
    """A class region in the (f, zeta) plane: ``mean`` (2,), ``cov`` (2, 2) of (f [Hz], zeta)."""

    name: str
    mean: Sequence[float]
    cov: Sequence[Sequence[float]]
    sigma: float = 3.0
    colour: str = "#7f7f7f"
    extra: dict = field(default_factory=dict)

    @classmethod
    def from_reference_class(cls, rc: Mapping, **kw) -> ClassRegion:
        """From a reference class dict with ``features`` names, ``mean`` and ``cov``: the (f, zeta)
        block of features ``f_hz`` and ``zeta`` (or ``f_hz@k`` and ``zeta@k`` of one mode k)."""
        feats = list(rc.get("features") or [])
        mean = np.asarray(rc["mean"], float)
        cov = np.asarray(rc["cov"], float)
        pairs = [(i, feats.index("zeta" + f[4:])) for i, f in enumerate(feats)
                 if f.startswith("f_hz") and "zeta" + f[4:] in feats]
        if not pairs:
            raise ValueError(f"class {rc.get('name')!r} has no (f_hz, zeta) feature pair: {feats}")
        idx = list(pairs[0])
        return cls(name=str(rc.get("name", "class")), mean=mean[idx].tolist(), cov=cov[np.ix_(idx, idx)].tolist(), **kw)


def pole_ellipse(pole: Mapping, plane: str = "fz", sigma: float = 3.0, n: int = 73) -> np.ndarray:
    """Boundary ``(n, 2)`` of one pole's sigma-ellipse: plane ``"z"`` (Re z, Im z) or ``"fz"`` (f, zeta)."""
    if plane == "z":
        return ellipse(np.array([pole["re"], pole["im"]]), np.asarray(pole["cov_z"], float), sigma, n)
    if plane == "fz":
        return ellipse(np.array([pole["f_hz"], pole["zeta"]]), np.asarray(pole["cov_fz"], float), sigma, n)
    raise ValueError(f"plane must be 'z' or 'fz', not {plane!r}")


def _finite_cov(p: Mapping, key: str) -> bool:
    c = np.asarray(p[key], float)
    return bool(np.all(np.isfinite(c)))


def draw_z_plane(ax, groups: Iterable[PoleGroup], sigma: float = 3.0, zoom: bool = True) -> None:
    """Poles and their sigma-ellipses on the z-plane, with the unit circle (stability boundary)."""
    t = np.linspace(0, 2 * np.pi, 721)
    ax.plot(np.cos(t), np.sin(t), color="k", lw=0.8, label="unit circle")
    pts = []
    for g in groups:
        for p in g.poles:
            if _finite_cov(p, "cov_z"):
                e = pole_ellipse(p, "z", sigma)
                ax.plot(e[:, 0], e[:, 1], color=g.colour, lw=0.6, alpha=0.7)
                pts.append(e)
        xy = np.array([[p["re"], p["im"]] for p in g.poles]).reshape(-1, 2)
        ax.plot(xy[:, 0], xy[:, 1], g.marker, ls="none", ms=3.5, color=g.colour, label=g.label)
        pts.append(xy)
    ax.set_xlabel("Re z")
    ax.set_ylabel("Im z")
    ax.set_aspect("equal", adjustable="box")  # limits are set below; the box takes the aspect
    ax.axhline(0, color="0.6", lw=0.5)
    ax.axvline(0, color="0.6", lw=0.5)
    allp = np.concatenate(pts) if pts else np.zeros((0, 2))
    if zoom and len(allp):
        lo, hi = allp.min(0), allp.max(0)
        # a square window around the data, so the equal-aspect panel keeps its full size
        half = 0.575 * max(hi[0] - lo[0], hi[1] - lo[1], 0.02)
        cx, cy = (lo + hi) / 2
        ax.set_xlim(cx - half, cx + half)
        ax.set_ylim(cy - half, cy + half)
    else:
        ax.set_xlim(-1.1, 1.1)
        ax.set_ylim(-1.1, 1.1)
    ax.set_title(f"z-plane, {sigma:g}-sigma ellipses")


def draw_fz_plane(ax, groups: Iterable[PoleGroup], sigma: float = 3.0, classes: Iterable[ClassRegion] = (),
                  means: bool = True) -> None:
    """Poles in the (f [Hz], zeta) plane with their sigma-ellipses, class regions and group means."""
    for c in classes:
        e = ellipse(np.asarray(c.mean, float), np.asarray(c.cov, float), c.sigma)
        ax.fill(e[:, 0], e[:, 1], color=c.colour, alpha=0.12, lw=0)
        ax.plot(e[:, 0], e[:, 1], color=c.colour, ls="--", lw=1.0)
        ax.annotate(c.name, (c.mean[0], c.mean[1]), color=c.colour, fontsize=8, ha="center")
    for g in groups:
        for p in g.poles:
            if _finite_cov(p, "cov_fz"):
                e = pole_ellipse(p, "fz", sigma)
                ax.plot(e[:, 0], e[:, 1], color=g.colour, lw=0.6, alpha=0.7)
        fz = np.array([[p["f_hz"], p["zeta"]] for p in g.poles]).reshape(-1, 2)
        ax.plot(fz[:, 0], fz[:, 1], g.marker, ls="none", ms=3.5, color=g.colour, label=f"{g.label} (n={len(fz)})")
        if means and len(fz):
            m = fz.mean(0)
            ax.plot(m[0], m[1], "X", ms=10, mec="k", mew=0.8, color=g.colour)
            ax.annotate(f"mean {m[0]:.1f} Hz, {m[1]:.3f}", (m[0], m[1]), xytext=(8, 8), textcoords="offset points",
                        fontsize=8, color=g.colour,
                        bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": g.colour, "alpha": 0.85})
    ax.set_xlabel("natural frequency f [Hz]")
    ax.set_ylabel("damping ratio zeta [-]")
    ax.grid(True, lw=0.3)
    ax.set_title(f"(f, zeta) plane, {sigma:g}-sigma ellipses")


def assign_colours(groups: Sequence[PoleGroup]) -> list[PoleGroup]:
    for i, g in enumerate(groups):
        if g.colour is None:
            g.colour = GROUP_COLOURS[i % len(GROUP_COLOURS)]
    return list(groups)


def plot_pole_map(groups: Sequence[PoleGroup], *, sigma: float = 3.0, classes: Sequence[ClassRegion] = (),
                  title: str | None = None, zoom: bool = True):
    """Two panels: z-plane (left) and (f, zeta) plane (right), every pole with its sigma-ellipse."""
    groups = assign_colours(list(groups))
    if not any(g.poles for g in groups):
        raise ValueError("no poles to draw (all windows empty, flagged or harmonic?)")
    fig, (az, af) = new_figure(2, 1, (11.0, 4.8))
    draw_z_plane(az, groups, sigma, zoom)
    draw_fz_plane(af, groups, sigma, classes)
    az.legend(fontsize=8, loc="best")
    af.legend(fontsize=8, loc="best")
    if title:
        fig.suptitle(title)
    return fig


def groups_from_doc(doc: Mapping, by: str = "channel", include_harmonics: bool = False) -> list[PoleGroup]:
    """Split a pole document into groups by ``channel`` or ``mode`` (or one group for ``none``)."""
    poles = flatten_poles(doc, include_harmonics=include_harmonics)
    if by == "none":
        return [PoleGroup("poles", poles)]
    if by not in ("channel", "mode"):
        raise ValueError(f"group by channel, mode or none, not {by!r}")
    keys = sorted({str(p.get(by)) for p in poles})
    return [PoleGroup(f"{by} {k}", [p for p in poles if str(p.get(by)) == k]) for k in keys]
