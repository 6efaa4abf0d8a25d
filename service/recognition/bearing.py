"""Rolling-bearing geometry, defect frequencies, and a small catalog of published geometries.

Defect frequencies of a bearing with ``n`` rolling elements of diameter ``d`` on pitch diameter
``D``, contact angle ``a``, inner ring turning at the shaft frequency f_r, outer ring fixed
(kinematics without slip; Harris, *Rolling Bearing Analysis*; Randall & Antoni 2011, eq. 1-4):

    BPFO = f_r n/2 (1 - d/D cos a)           outer-race defect, ball pass frequency outer
    BPFI = f_r n/2 (1 + d/D cos a)           inner-race defect, ball pass frequency inner
    BSF  = f_r D/(2 d) (1 - (d/D cos a)^2)   ball spin (a ball defect strikes both races: 2 BSF)
    FTF  = f_r 1/2 (1 - d/D cos a)           cage (fundamental train) frequency

Real bearings slip 1-2 %, so a measured line sits within a few per cent of these values; the
envelope analysis (:mod:`.envelope`) searches that tolerance instead of trusting the exact rate.

``--bearing`` on the command line takes a catalog name (``cwru-de-6205``) or a geometry
``n=9,d=7.94mm,D=39.04mm[,angle=0deg]`` (lengths in mm or in, angle in deg or rad; only the ratio
d/D matters).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

_LENGTH = {"mm": 1e-3, "in": 0.0254, "m": 1.0}


@dataclass(frozen=True)
class Bearing:
    """Geometry of a rolling bearing: element count ``n``, element diameter ``d_m`` and pitch
    diameter ``pitch_m`` [m], contact angle ``angle_rad`` [rad]; ``source`` says where it is from."""

    name: str
    n: int
    d_m: float
    pitch_m: float
    angle_rad: float = 0.0
    source: str = ""

    def __post_init__(self):
        if self.n < 3:
            raise ValueError(f"bearing {self.name!r}: need at least 3 rolling elements, got {self.n}")
        if not (0 < self.d_m < self.pitch_m):
            raise ValueError(f"bearing {self.name!r}: need 0 < d < D, got d={self.d_m} m, D={self.pitch_m} m")
        if not (0 <= self.angle_rad < math.pi / 2):
            raise ValueError(f"bearing {self.name!r}: contact angle {self.angle_rad} rad outside [0, pi/2)")

    def orders(self) -> dict[str, float]:
        """Defect frequencies as multiples of the shaft frequency (equations in the module doc)."""
        r = self.d_m / self.pitch_m * math.cos(self.angle_rad)
        return {"bpfo": self.n / 2 * (1 - r), "bpfi": self.n / 2 * (1 + r),
                "bsf": self.pitch_m / (2 * self.d_m) * (1 - r * r), "ftf": 0.5 * (1 - r)}

    def frequencies(self, shaft_hz: float) -> dict[str, float]:
        """Defect frequencies [Hz] at shaft frequency ``shaft_hz`` [Hz], plus ``shaft`` itself."""
        if not shaft_hz > 0:
            raise ValueError(f"shaft frequency must be positive, got {shaft_hz} Hz")
        return {k: v * shaft_hz for k, v in self.orders().items()} | {"shaft": float(shaft_hz)}


CATALOG: dict[str, Bearing] = {
    # Case Western Reserve University Bearing Data Center, "Bearing specifications" page
    # (https://engineering.case.edu/bearingdatacenter/apparatus-and-procedures): drive-end bearing
    # 6205-2RS JEM SKF, deep groove ball bearing: inside diameter 0.9843 in, outside 2.0472 in,
    # thickness 0.5906 in, ball diameter 0.3126 in, pitch diameter 1.537 in, 9 balls. The data
    # centre's table gives the defect frequencies as multiples of running speed: BPFI 5.4152,
    # BPFO 3.5848, FTF 0.39828, BSF 4.7135 (the page's BSF counts both race contacts, i.e. 2 x our BSF).
    "cwru-de-6205": Bearing("cwru-de-6205", n=9, d_m=0.3126 * 0.0254, pitch_m=1.537 * 0.0254, angle_rad=0.0,
                            source="CWRU Bearing Data Center, drive end SKF 6205-2RS JEM (9 balls, d 0.3126 in, "
                                   "D 1.537 in)"),
    # same page, fan-end bearing 6203-2RS JEM SKF: 8 balls, d 0.2656 in, D 1.122 in
    "cwru-fe-6203": Bearing("cwru-fe-6203", n=8, d_m=0.2656 * 0.0254, pitch_m=1.122 * 0.0254, angle_rad=0.0,
                            source="CWRU Bearing Data Center, fan end SKF 6203-2RS JEM (8 balls, d 0.2656 in, "
                                   "D 1.122 in)"),
}


def _length(text: str, key: str) -> float:
    t = text.strip().lower()
    for unit, scale in _LENGTH.items():
        if t.endswith(unit):
            t, s = t[: -len(unit)], scale
            break
    else:
        raise ValueError(f"bearing geometry: {key}={text!r} needs a unit (mm, in or m)")
    return float(t) * s


def parse_bearing(text: str) -> Bearing:
    """A catalog name (see :data:`CATALOG`) or ``n=9,d=7.94mm,D=39.04mm[,angle=0deg]``.

    Raises ``ValueError`` naming what is wrong (unknown name, missing key, missing unit).
    """
    text = text.strip()
    if text in CATALOG:
        return CATALOG[text]
    if "=" not in text:
        raise ValueError(f"unknown bearing {text!r}; catalog: {sorted(CATALOG)}, or give n=..,d=..mm,D=..mm")
    kv = {}
    for part in text.split(","):
        k, sep, v = part.partition("=")
        if not sep:
            raise ValueError(f"bearing geometry: {part!r} is not key=value")
        kv[k.strip()] = v.strip()
    missing = {"n", "d", "D"} - set(kv)
    if missing:
        raise ValueError(f"bearing geometry {text!r} lacks {sorted(missing)}")
    angle = kv.get("angle", "0deg").lower()
    if angle.endswith("deg"):
        a = math.radians(float(angle[:-3]))
    elif angle.endswith("rad"):
        a = float(angle[:-3])
    else:
        a = math.radians(float(angle))
    try:
        n = int(kv["n"])
    except ValueError:
        raise ValueError(f"bearing geometry: n={kv['n']!r} is not an integer") from None
    return Bearing(text, n=n, d_m=_length(kv["d"], "d"), pitch_m=_length(kv["D"], "D"), angle_rad=a,
                   source="given on the command line")
