"""Malfunctions as typed elements that stamp themselves on the model (ROSS-style composition).

Each malfunction is a frozen dataclass with validated fields in SI units and a ``stamp(draft)``
method that adds its terms to a :class:`service.physics.assembly.ModelDraft`; ``build_model`` is a
loop over them. Node numbers are 1-based as in the rig file. Defaults refer to the seed rig (disk
node 6, bearings at nodes 3 and 15). ``stage``: SUPPORT_REPLACE and SUPPORT_EDIT act on the supports
before they are assembled, LOAD after (forces, springs, contacts).

Unbalance(mass=2e-3 [kg], radius=0.035 [m], phase=0 [rad], node=6)
    extra rotating 1X force m r (Omega^2 cos(phi + phase) + Omega' sin(phi + phase), ...).
SupportAnisotropy(ratio=1.06 [-] (kxx / kyy), node=0 (0: every linear support))
    kxx <- k sqrt(ratio), kyy <- k / sqrt(ratio): the geometric mean is kept.
Looseness(gap=20e-6 [m], k_ratio=0.3 [-], node=15, axes=3 (1 x, 2 y, 3 both))
    the linear support stiffness k at ``node`` becomes piecewise (bearings.LOOSE): k while seated
    (u < 0), k_ratio k while lifted off by 0..gap, k again on the stop; damping kept. Signatures:
    lower linearised frequency, 2X and 3X; 1/2X (period doubling) only in the regime of
    ``LOOSENESS_SUBHARMONIC`` below (docs/model_vs_seed.md, section 5).
Preload(force=10 [N], direction=pi/2 [rad] ("x", "y", "-x", "-y" accepted), node=10,
        k=None [N/m] (None: force / 2 mm, the preload frame's springs))
    static force plus the frame stiffness in its direction.
Rub(clearance=100e-6 [m], k_contact=1e6 [N/m], mu=0.1 [-], node=6, angle=pi/2 [rad] (rub screw
    direction), annular=False (True: full annular stator))
OilWhirl(model="short" | "long" | "heuristic", node=15, clearance=220e-6 [m], mu=0.02 [Pa s],
         L=0.03 [m], D=0.051 [m], lam=0.48 [-], d=3700 [N s/m], m_f=0.1 [kg], k0 [N/m],
         kappa1 [N/m], kappa2 [N s/m])
    replaces the support at ``node`` by the fluid film (seed-b Table 6 by default).
Misalignment(force=1.0 [N], phase=0 [rad], node=1, static=0 [N], direction=pi/2 [rad])
    rotating 2X force force (cos(2 phi + phase), sin(2 phi + phase)) plus an optional static radial
    force ``static`` in ``direction``.

At the CLI/TOML edge a fault is written ``NAME:param=value,...`` (``preload:force=10,direction=y``):
:data:`FAULTS` maps the name to its class, :func:`parse_fault` reads the text, :func:`fault_text`
writes it back (round trip), :func:`as_faults` accepts instances, texts or dicts.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import ClassVar

from service.physics import bearings as brg
from service.physics.assembly import ModelDraft, NonlinearElement
from service.physics.rig import Support

SUPPORT_REPLACE, SUPPORT_EDIT, LOAD = 0, 1, 2
_DIRECTIONS = {"x": 0.0, "y": math.pi / 2, "-x": math.pi, "-y": -math.pi / 2}


def direction_angle(v) -> float:
    """'x' -> 0, 'y' -> pi/2, '-x' -> pi, '-y' -> -pi/2, or an angle [rad] (number or its text)."""
    if isinstance(v, str):
        if v in _DIRECTIONS:
            return _DIRECTIONS[v]
        try:
            return float(v)
        except ValueError:
            raise ValueError(f"direction {v!r}: expected x, y, -x, -y or an angle [rad]") from None
    return float(v)


def _set(obj, name: str, value) -> None:
    object.__setattr__(obj, name, value)  # frozen dataclass: normalise a field in __post_init__


def _real(obj, *names: str, minimum: float | None = None, maximum: float | None = None) -> None:
    """Fields ``names`` as finite floats within [minimum, maximum] (error names fault and field)."""
    for n in names:
        v = getattr(obj, n)
        try:
            f = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"fault {obj.name}: {n}={v!r} is not a number") from None
        if not math.isfinite(f) or (minimum is not None and f < minimum) or (maximum is not None and f > maximum):
            lo = "" if minimum is None else f"{minimum} <= "
            hi = "" if maximum is None else f" <= {maximum}"
            raise ValueError(f"fault {obj.name}: need finite {lo}{n}{hi}, got {v!r}")
        _set(obj, n, f)


def _node(obj, n: str = "node", minimum: int = 1) -> None:
    v = getattr(obj, n)
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"fault {obj.name}: {n}={v!r} is not a node number") from None
    if f != int(f) or f < minimum:
        raise ValueError(f"fault {obj.name}: {n} must be an integer >= {minimum}, got {v!r}")
    _set(obj, n, int(f))


@dataclass(frozen=True)
class Unbalance:
    mass: float = 2e-3  # [kg]
    radius: float = 0.035  # [m]
    phase: float = 0.0  # [rad]
    node: int = 6
    name: ClassVar[str] = "unbalance"
    stage: ClassVar[int] = LOAD

    def __post_init__(self):
        _real(self, "mass", "radius", minimum=0.0)
        _real(self, "phase")
        _node(self)

    def stamp(self, draft: ModelDraft) -> None:
        draft.add_unbalance(draft.node(self.node, self.name), self.mass * self.radius, self.phase, self.name)


@dataclass(frozen=True)
class SupportAnisotropy:
    ratio: float = 1.06  # kxx / kyy [-]
    node: int = 0  # 0: every linear support
    name: ClassVar[str] = "support_anisotropy"
    stage: ClassVar[int] = SUPPORT_EDIT

    def __post_init__(self):
        _real(self, "ratio")
        if not self.ratio > 0:
            raise ValueError("support_anisotropy: ratio must be positive")
        _node(self, minimum=0)

    def stamp(self, draft: ModelDraft) -> None:
        node = 0 if self.node == 0 else draft.node(self.node, self.name)
        r = math.sqrt(self.ratio)
        if not draft.edit_linear(node, lambda s: dataclasses.replace(s, kxx=s.kxx * r, kyy=s.kyy / r), self.name):
            raise ValueError(f"support_anisotropy at node {node}: there is no linear support there")


@dataclass(frozen=True)
class Looseness:
    gap: float = 20e-6  # [m]
    k_ratio: float = 0.3  # stiffness while lifted off, relative [-]
    node: int = 15
    axes: int = 3  # 1 x, 2 y, 3 both
    name: ClassVar[str] = "looseness"
    stage: ClassVar[int] = SUPPORT_EDIT

    def __post_init__(self):
        _real(self, "k_ratio", minimum=0.0, maximum=1.0)
        _real(self, "gap", minimum=0.0)
        _node(self)
        _node(self, "axes")
        if self.axes not in (1, 2, 3):
            raise ValueError(f"fault looseness: axes must be 1 (x), 2 (y) or 3 (both), got {self.axes}")

    def stamp(self, draft: ModelDraft) -> None:
        draft.loosen(draft.node(self.node, self.name), self.k_ratio, self.gap, self.axes, self.name)


@dataclass(frozen=True)
class Preload:
    force: float = 10.0  # [N]
    direction: float = math.pi / 2  # [rad] from x towards y ("x", "y", "-x", "-y" accepted)
    node: int = 10
    k: float | None = None  # frame stiffness along ``direction`` [N/m]; None: force / 2 mm

    name: ClassVar[str] = "preload"
    stage: ClassVar[int] = LOAD

    def __post_init__(self):
        _real(self, "force")
        _set(self, "direction", direction_angle(self.direction))
        _real(self, "direction")
        _node(self)
        if self.k is None:
            _set(self, "k", self.force / 2e-3)
        _real(self, "k")

    def stamp(self, draft: ModelDraft) -> None:
        nd = draft.node(self.node, self.name)
        draft.add_static_force(nd, self.force, self.direction, self.name)
        draft.add_directional_stiffness(nd, self.k, self.direction, self.name)


@dataclass(frozen=True)
class Rub:
    clearance: float = 100e-6  # [m]
    k_contact: float = 1e6  # [N/m]
    mu: float = 0.1  # Coulomb friction [-]
    node: int = 6
    angle: float = math.pi / 2  # rub screw direction [rad]
    annular: bool = False  # True: full annular stator
    name: ClassVar[str] = "rub"
    stage: ClassVar[int] = LOAD

    def __post_init__(self):
        _real(self, "clearance", "k_contact", "mu", minimum=0.0)
        _real(self, "angle")
        _node(self)
        if self.annular not in (0, 1):
            raise ValueError(f"fault rub: annular must be 0/1 (false/true), got {self.annular!r}")
        _set(self, "annular", bool(self.annular))

    def stamp(self, draft: ModelDraft) -> None:
        p = brg.params_vector([self.k_contact, self.mu, self.clearance, self.angle, float(self.annular)])
        draft.add_element(NonlinearElement(brg.RUB, draft.node(self.node, self.name), p, "rub"), self.name)


@dataclass(frozen=True)
class OilWhirl:
    model: str = "short"  # "short" | "long" | "heuristic"
    node: int = 15
    clearance: float = 220e-6  # [m]
    mu: float = 0.02  # [Pa s]
    L: float = 0.03  # [m]
    D: float = 0.051  # [m]
    lam: float = 0.48  # [-]
    d: float = 3700.0  # [N s/m]
    m_f: float = 0.1  # [kg]
    k0: float = 0.0  # [N/m]
    kappa1: float = 0.0  # [N/m]
    kappa2: float = 0.0  # [N s/m]
    name: ClassVar[str] = "oil_whirl"
    stage: ClassVar[int] = SUPPORT_REPLACE

    def __post_init__(self):
        if self.model not in ("short", "long", "heuristic"):
            raise ValueError(f"oil_whirl: model must be short, long or heuristic, not {self.model!r}")
        _node(self)
        _real(self, "clearance", "mu", "L", "D", "d", "m_f", minimum=0.0)
        _real(self, "lam", "k0", "kappa1", "kappa2")

    def stamp(self, draft: ModelDraft) -> None:
        new = Support(node=draft.node(self.node, self.name), kind=self.model, clearance=self.clearance, mu=self.mu,
                      L=self.L, D=self.D,
                      lam=self.lam, d=self.d, m_f=self.m_f, k0=self.k0, kappa1=self.kappa1, kappa2=self.kappa2)
        draft.replace_support(new, self.name)


@dataclass(frozen=True)
class Misalignment:
    force: float = 1.0  # rotating 2X force [N]
    phase: float = 0.0  # [rad]
    node: int = 1
    static: float = 0.0  # static radial force [N]
    direction: float = math.pi / 2  # of the static force [rad] ("x", "y", "-x", "-y" accepted)
    name: ClassVar[str] = "misalignment"
    stage: ClassVar[int] = LOAD

    def __post_init__(self):
        _real(self, "force", "phase", "static")
        _set(self, "direction", direction_angle(self.direction))
        _real(self, "direction")
        _node(self)

    def stamp(self, draft: ModelDraft) -> None:
        nd = draft.node(self.node, self.name)
        draft.add_2x_force(nd, self.force, self.phase, self.name)
        draft.add_static_force(nd, self.static, self.direction, self.name)


Fault = Unbalance | SupportAnisotropy | Looseness | Preload | Rub | OilWhirl | Misalignment
FAULT_TYPES = (Unbalance, SupportAnisotropy, Looseness, Preload, Rub, OilWhirl, Misalignment)
FAULTS: dict[str, type] = {c.name: c for c in FAULT_TYPES}  # the CLI/TOML name -> class registry
_STRING_FIELDS = {"direction", "model"}  # text kept as text when parsed (direction: "x", "y", ...)

# Names, fields and defaults (what `polewatch simulate --list-faults` prints).
DEFAULTS: dict[str, dict[str, object]] = {n: {f.name: f.default for f in dataclasses.fields(c)} for n, c in FAULTS.items()}

# A documented parameter set in which looseness produces its 1/2X subharmonic (period doubling) on seed-a.
# Muszynska / Bently & Hatch: a loose support driven by 1X unbalance doubles its period when the running
# speed is near twice the natural frequency of the loosened system and the rotor alternates between seated
# and free flight. On seed-a that needs (all found by sweeping steady runs, docs/model_vs_seed.md section 5):
#   * the loose support at node 3, the bearing next to the disk: there the support carries most of the first
#     mode's stiffness (k_ratio 0.05 lowers f1 from 37.4 to 21 Hz); at node 15 f1 moves < 2 Hz and no 1/2X
#     appears at any speed or gap tried;
#   * a static load seating it: gravity (rig.gravity = 9.81 m/s^2 along -y, sag ~25 um at node 3), the
#     loose direction along it (axes = 2), lift-off by the unbalance (4 g at 35 mm; the seed's 2 g does not
#     lift the carrier far enough), a clearance the carrier can fly in (gap 50-150 um; 20-30 um does not);
#   * running speed 4200-4350 rpm (1/2X at 35-36 Hz). At 4300 rpm the probe's vertical 1/2X is ~24 um,
#     as large as 1X (~22 um), five orders of magnitude above the healthy run's line; the once-per-turn
#     samples alternate between two values (period 2).
# Use: simulate_run(dataclasses.replace(load_rig("seed-a"), gravity=...), "steady", rpm_max=rpm, faults=faults)
LOOSENESS_SUBHARMONIC: dict[str, object] = {
    "rig": "seed-a",
    "gravity": 9.81,  # [m/s^2]
    "rpm": 4300.0,  # [rpm]
    "faults": (Unbalance(mass=4e-3), Looseness(gap=100e-6, k_ratio=0.05, node=3, axes=2)),
}


def make_fault(name: str, params: dict | None = None) -> Fault:
    """The fault class registered as ``name`` built from ``params`` (clear error on unknown names)."""
    cls = FAULTS.get(name)
    if cls is None:
        raise ValueError(f"unknown fault {name!r}; known: {', '.join(FAULTS)}")
    params = dict(params or {})
    unknown = set(params) - set(DEFAULTS[name])
    if unknown:
        raise ValueError(f"fault {name}: unknown parameter(s) {sorted(unknown)}; known: {sorted(DEFAULTS[name])}")
    return cls(**params)


def parse_fault(text: str) -> Fault:
    """Parse ``NAME:param=value,...`` (e.g. ``preload:force=10,direction=y``)."""
    name, _, rest = text.partition(":")
    name = name.strip()
    params: dict[str, object] = {}
    for item in filter(None, (s.strip() for s in rest.split(","))):
        key, eq, val = item.partition("=")
        if not eq:
            raise ValueError(f"fault {text!r}: expected param=value, got {item!r}")
        key = key.strip()
        val = val.strip()
        if key in _STRING_FIELDS:
            params[key] = val
        else:
            try:
                params[key] = float(val)
            except ValueError:
                raise ValueError(f"fault {text!r}: {key}={val!r} is not a number") from None
    return make_fault(name, params)


def fault_text(f: Fault) -> str:
    """``NAME:param=value,...`` with every field (``parse_fault(fault_text(f)) == f``)."""
    items = ",".join(f"{k}={int(v) if isinstance(v, bool) else v!r}".replace("'", "") for k, v in dataclasses.asdict(f).items())
    return f"{f.name}:{items}"


def as_faults(faults) -> tuple[Fault, ...]:
    """Accept fault instances, 'name:k=v' strings or {'name':..., 'params': {...}} / {'name':..., k: v} dicts."""
    out = []
    for f in faults or ():
        if isinstance(f, FAULT_TYPES):
            out.append(f)
        elif isinstance(f, str):
            out.append(parse_fault(f))
        elif isinstance(f, dict):
            d = dict(f)
            name = d.pop("name")
            out.append(make_fault(name, dict(d.pop("params", {}), **d)))
        else:
            raise ValueError(f"fault {f!r}: expected one of {', '.join(c.__name__ for c in FAULT_TYPES)}, 'name:k=v' or dict")
    return tuple(out)
