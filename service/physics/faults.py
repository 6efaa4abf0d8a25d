"""Malfunctions as plain, parameterised extensions of a rig (names and units are the API).

Each fault is a :class:`Fault` (``name`` + ``params`` dict, SI units) and is parsed from the CLI form
``NAME:param=value,param=value``. Node numbers are 1-based as in the rig file. Defaults refer to the
seed rig (disk node 6, bearings at nodes 3 and 15).

unbalance           mass [kg] = 2e-3, radius [m] = 0.035, phase [rad] = 0, node = 6
                    extra rotating 1X force m r (Omega^2 cos(phi + phase) + Omega' sin(phi + phase), ...).
support_anisotropy  ratio [-] = 1.06 (kxx / kyy), node = 0 (0: every linear support)
                    kxx <- k sqrt(ratio), kyy <- k / sqrt(ratio): the geometric mean is kept.
looseness           gap [m] = 20e-6, k_ratio [-] = 0.3, node = 15, axes = 3 (1 x, 2 y, 3 both)
                    the linear support stiffness k at ``node`` becomes piecewise (bearings.LOOSE): k while
                    seated (u < 0), k_ratio k while lifted off by 0..gap, k again on the stop; damping kept.
                    Signatures: lower linearised frequency, 2X and 3X; 1/2X (period doubling) only in the
                    regime of ``LOOSENESS_SUBHARMONIC`` below (docs/model_vs_seed.md, section 5).
preload             force [N] = 10, direction = "y" (or "x", or an angle [rad]), node = 10,
                    k [N/m] = force / 2 mm (the preload frame's springs)
                    static force plus the frame stiffness in its direction.
rub                 clearance [m] = 100e-6, k_contact [N/m] = 1e6, mu [-] = 0.1, node = 6,
                    angle [rad] = pi/2 (rub screw direction), annular = 0 (1: full annular stator)
oil_whirl           model = "short" | "long" | "heuristic", node = 15, clearance [m] = 220e-6, mu [Pa s] = 0.02,
                    L [m] = 0.03, D [m] = 0.051, lam = 0.48, d [N s/m] = 3700, m_f [kg] = 0.1, k0, kappa1, kappa2
                    replaces the support at ``node`` by the fluid film (seed-b Table 6 by default).
misalignment        force [N] = 1.0, phase [rad] = 0, node = 1, static [N] = 0, direction = "y"
                    rotating 2X force force (cos(2 phi + phase), sin(2 phi + phase)) plus an optional static
                    radial force ``static`` in ``direction``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

DEFAULTS: dict[str, dict[str, object]] = {
    "unbalance": {"mass": 2e-3, "radius": 0.035, "phase": 0.0, "node": 6},
    "support_anisotropy": {"ratio": 1.06, "node": 0},
    "looseness": {"gap": 20e-6, "k_ratio": 0.3, "node": 15, "axes": 3},
    "preload": {"force": 10.0, "direction": "y", "node": 10, "k": None},
    "rub": {"clearance": 100e-6, "k_contact": 1e6, "mu": 0.1, "node": 6, "angle": math.pi / 2, "annular": 0},
    "oil_whirl": {"model": "short", "node": 15, "clearance": 220e-6, "mu": 0.02, "L": 0.03, "D": 0.051,
                  "lam": 0.48, "d": 3700.0, "m_f": 0.1, "k0": 0.0, "kappa1": 0.0, "kappa2": 0.0},
    "misalignment": {"force": 1.0, "phase": 0.0, "node": 1, "static": 0.0, "direction": "y"},
}
_STRING_PARAMS = {"direction", "model"}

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
    "faults": ("unbalance:mass=4e-3", "looseness:gap=100e-6,k_ratio=0.05,node=3,axes=2"),
}


@dataclass(frozen=True)
class Fault:
    name: str
    params: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.name not in DEFAULTS:
            raise ValueError(f"unknown fault {self.name!r}; known: {', '.join(DEFAULTS)}")
        unknown = set(self.params) - set(DEFAULTS[self.name])
        if unknown:
            raise ValueError(f"fault {self.name}: unknown parameter(s) {sorted(unknown)}; known: {sorted(DEFAULTS[self.name])}")

    def get(self, key: str):
        """Parameter value with the documented default."""
        v = self.params.get(key, DEFAULTS[self.name][key])
        if key == "k" and self.name == "preload" and v is None:
            return float(self.get("force")) / 2e-3
        return v


def direction_angle(v) -> float:
    """'x' -> 0, 'y' -> pi/2, '-y' -> -pi/2, or an angle [rad]."""
    if isinstance(v, str):
        table = {"x": 0.0, "y": math.pi / 2, "-x": math.pi, "-y": -math.pi / 2}
        if v in table:
            return table[v]
        return float(v)
    return float(v)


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
        if key in _STRING_PARAMS:
            params[key] = val
        else:
            try:
                params[key] = float(val)
            except ValueError:
                raise ValueError(f"fault {text!r}: {key}={val!r} is not a number") from None
    return Fault(name, params)


def as_faults(faults) -> tuple[Fault, ...]:
    """Accept Fault objects, 'name:k=v' strings or {'name':..., 'params': {...}} / {'name':..., k: v} dicts."""
    out = []
    for f in faults or ():
        if isinstance(f, Fault):
            out.append(f)
        elif isinstance(f, str):
            out.append(parse_fault(f))
        elif isinstance(f, dict):
            d = dict(f)
            name = d.pop("name")
            out.append(Fault(name, dict(d.pop("params", {}), **d)))
        else:
            raise ValueError(f"fault {f!r}: expected Fault, 'name:k=v' or dict")
    return tuple(out)
