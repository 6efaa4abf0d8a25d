"""Rig description: shaft sections, disks, supports, unbalances, probe; loaded from TOML files.

A rig file is human-editable TOML in SI units (see ``rigs/seed-a.toml`` for the documented fields).
Nodes are numbered from 1 in files and in this API, as in the seed's Fig. 10.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass, replace
from pathlib import Path

RIG_DIR = Path(__file__).with_name("rigs")

LINEAR_KINDS = ("linear",)
FLUID_KINDS = ("short", "long", "heuristic")


@dataclass(frozen=True)
class Disk:
    node: int
    mass: float  # [kg]
    Id: float  # transverse inertia [kg m^2]
    Ip: float  # polar inertia [kg m^2]


@dataclass(frozen=True)
class Support:
    """A bearing at ``node``. ``kind`` "linear": k/c coefficients [N/m], [N s/m] (force = -K u - C u').

    Fluid-film kinds "short" (seed eq. 10), "long" (eq. 13-14), "heuristic" (eq. 6-7) use clearance [m],
    mu [Pa s], L, D [m], and for "heuristic" lam [-], d [N s/m], m_f [kg], k0 [N/m], kappa1 [N/m],
    kappa2 [N s/m].
    """

    node: int
    kind: str = "linear"
    kxx: float = 0.0
    kyy: float = 0.0
    kxy: float = 0.0
    kyx: float = 0.0
    cxx: float = 0.0
    cyy: float = 0.0
    cxy: float = 0.0
    cyx: float = 0.0
    clearance: float = 0.0
    mu: float = 0.0
    L: float = 0.0
    D: float = 0.0
    lam: float = 0.5
    d: float = 0.0
    m_f: float = 0.0
    k0: float = 0.0
    kappa1: float = 0.0
    kappa2: float = 0.0


@dataclass(frozen=True)
class Unbalance:
    node: int
    mass: float  # [kg]
    radius: float  # [m]
    phase: float = 0.0  # [rad], measured from x towards y at shaft angle 0


@dataclass(frozen=True)
class Rig:
    name: str
    lengths: tuple[float, ...]  # section lengths [m]
    diameters: tuple[float, ...]  # outer diameters [m]
    E: float = 2.11e11
    G: float = 8.12e10
    rho: float = 7810.0
    shear: bool = True
    damping_beta: float = 0.0  # stiffness-proportional shaft damping [s]
    inner_diameters: tuple[float, ...] | None = None
    disks: tuple[Disk, ...] = ()
    supports: tuple[Support, ...] = ()
    unbalances: tuple[Unbalance, ...] = ()
    probe_node: int = 15
    force_noise: float = 0.0  # broadband force sd per axis and output sample [N]
    noise_node: int = 6
    gravity: float = 0.0  # [m/s^2] along -y
    description: str = ""
    source: str = ""

    @property
    def n_nodes(self) -> int:
        return len(self.lengths) + 1

    def node_z(self):
        """Axial node positions [m] (node 1 at z = 0)."""
        import numpy as np

        return np.concatenate(([0.0], np.cumsum(self.lengths)))

    def with_(self, **changes) -> Rig:
        return replace(self, **changes)


def _positive(name: str, v: float) -> float:
    v = float(v)
    if not v > 0:
        raise ValueError(f"rig: {name} must be positive, got {v!r}")
    return v


def rig_from_dict(d: dict, source: str = "") -> Rig:
    """Build and validate a :class:`Rig` from the parsed TOML structure."""
    try:
        sh = d["shaft"]
        lengths = tuple(_positive("shaft.lengths", v) for v in sh["lengths"])
        diam = tuple(_positive("shaft.diameters", v) for v in sh["diameters"])
    except KeyError as e:
        raise ValueError(f"rig {source or d.get('name')!r}: missing field {e}") from None
    if len(lengths) != len(diam):
        raise ValueError(f"rig: {len(lengths)} section lengths but {len(diam)} diameters")
    n_nodes = len(lengths) + 1

    def node(v, what):
        v = int(v)
        if not 1 <= v <= n_nodes:
            raise ValueError(f"rig: {what} node {v} outside 1..{n_nodes}")
        return v

    disks = tuple(Disk(node(x["node"], "disk"), _positive("disk mass", x["mass"]), float(x.get("Id", 0.0)),
                       float(x.get("Ip", 0.0))) for x in d.get("disks", []))
    sups = []
    for x in d.get("supports", []):
        x = dict(x)
        kind = x.pop("kind", "linear")
        if kind not in LINEAR_KINDS + FLUID_KINDS:
            raise ValueError(f"rig: support kind {kind!r} unknown (linear, short, long, heuristic)")
        n = node(x.pop("node"), "support")
        unknown = set(x) - set(Support.__dataclass_fields__)
        if unknown:
            raise ValueError(f"rig: unknown support fields {sorted(unknown)}")
        s = Support(node=n, kind=kind, **{k: float(v) for k, v in x.items()})
        if kind in FLUID_KINDS and kind != "heuristic":
            for f in ("clearance", "mu", "L", "D"):
                _positive(f"support.{f}", getattr(s, f))
        sups.append(s)
    unb = tuple(Unbalance(node(x["node"], "unbalance"), float(x["mass"]), float(x["radius"]), float(x.get("phase", 0.0)))
                for x in d.get("unbalances", []))
    exc = d.get("excitation", {})
    inner = sh.get("inner_diameters")
    return Rig(
        name=str(d.get("name", Path(source).stem if source else "rig")),
        lengths=lengths,
        diameters=diam,
        E=float(sh.get("E", 2.11e11)),
        G=float(sh.get("G", 8.12e10)),
        rho=float(sh.get("rho", 7810.0)),
        shear=bool(sh.get("shear", True)),
        damping_beta=float(sh.get("damping_beta", 0.0)),
        inner_diameters=tuple(float(v) for v in inner) if inner else None,
        disks=disks,
        supports=tuple(sups),
        unbalances=unb,
        probe_node=node(d.get("probe", {}).get("node", n_nodes), "probe"),
        force_noise=float(exc.get("force_noise", 0.0)),
        noise_node=node(exc.get("node", disks[0].node if disks else 1), "excitation"),
        gravity=float(exc.get("gravity", 0.0)),
        description=str(d.get("description", "")),
        source=source,
    )


def shipped_rigs() -> list[str]:
    return sorted(p.stem for p in RIG_DIR.glob("*.toml"))


def load_rig(name_or_path: str | Path | Rig) -> Rig:
    """A shipped rig by name (``"seed-a"``, ``"seed-b"``) or a TOML file by path."""
    if isinstance(name_or_path, Rig):
        return name_or_path
    p = Path(name_or_path)
    if not p.suffix and (RIG_DIR / f"{p.name}.toml").exists() and not p.exists():
        p = RIG_DIR / f"{p.name}.toml"
    if not p.is_file():
        raise ValueError(f"rig {str(name_or_path)!r}: not a shipped rig ({', '.join(shipped_rigs())}) nor a file")
    try:
        d = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"rig file {p}: {e}") from None
    return rig_from_dict(d, source=str(p))
