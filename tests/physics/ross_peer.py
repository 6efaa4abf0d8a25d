"""The same rotor in ROSS (ross-rotordynamics), the peer implementation the tests compare against."""
from __future__ import annotations

import warnings

from service.physics.rig import Rig, load_rig


def import_ross():
    """ROSS module, or None if it cannot be imported (ROSS 2.3 needs plotly<7)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import ross  # noqa: F401
        return ross
    except Exception:  # any import failure means: no peer here
        return None


def ross_rotor(rig: Rig | str):
    """ROSS Rotor with the shaft sections, disks and linear supports of ``rig`` (0-based ROSS nodes)."""
    import ross as rs

    rig = load_rig(rig)
    steel = rs.Material(name="pw_steel", rho=rig.rho, E=rig.E, G_s=rig.G)
    inner = rig.inner_diameters or (0.0,) * len(rig.lengths)
    shaft = [rs.ShaftElement(L=L, idl=di, odl=d, material=steel, n=i, shear_effects=rig.shear, rotary_inertia=True, gyroscopic=True, beta=rig.damping_beta)
             for i, (L, d, di) in enumerate(zip(rig.lengths, rig.diameters, inner))]
    disks = [rs.DiskElement(n=dk.node - 1, m=dk.mass, Id=dk.Id, Ip=dk.Ip) for dk in rig.disks]
    brgs = []
    for s in rig.supports:
        if s.kind != "linear":
            raise ValueError("ross_rotor: only linear supports")
        brgs.append(rs.BearingElement(n=s.node - 1, kxx=s.kxx, kyy=s.kyy, kxy=s.kxy, kyx=s.kyx, cxx=s.cxx, cyy=s.cyy, cxy=s.cxy, cyx=s.cyx))
    return rs.Rotor(shaft, disks, brgs)
