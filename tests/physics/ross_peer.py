"""The same rotor in ROSS (ross-rotordynamics), the peer implementation the tests compare against."""
from __future__ import annotations

import os
import warnings

from service.physics.rig import Rig, load_rig

INSTALL = "pip install ross-rotordynamics==2.3.0 'plotly<7' (the [test] extra)"


def in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")


def import_ross():
    """The ROSS module; None only when the ``ross`` package is not installed and not in CI.

    Anything else is an error, not a skip: a ROSS that is installed but fails to import (ROSS 2.3
    breaks with plotly >= 7) is a broken environment, and in CI (env CI=true) a missing ROSS must
    fail the run loudly, since the peer check is the only one of the FE model against other code.
    """
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import ross
    except ModuleNotFoundError as e:
        if e.name == "ross" and not in_ci():
            return None
        raise ImportError(f"ROSS peer not importable ({e}); {INSTALL}") from e
    return ross


def ross_rotor(rig: Rig | str):
    """ROSS Rotor with the shaft sections, disks and linear supports of ``rig`` (0-based ROSS nodes)."""
    import ross as rs

    rig = load_rig(rig)
    steel = rs.Material(name="pw_steel", rho=rig.rho, E=rig.E, G_s=rig.G)
    inner = rig.inner_diameters or (0.0,) * len(rig.lengths)
    shaft = [rs.ShaftElement(L=L, idl=di, odl=d, material=steel, n=i, shear_effects=rig.shear, rotary_inertia=True,
                             gyroscopic=True, beta=rig.damping_beta)
             for i, (L, d, di) in enumerate(zip(rig.lengths, rig.diameters, inner))]
    disks = [rs.DiskElement(n=dk.node - 1, m=dk.mass, Id=dk.Id, Ip=dk.Ip) for dk in rig.disks]
    brgs = []
    for s in rig.supports:
        if s.kind != "linear":
            raise ValueError("ross_rotor: only linear supports")
        brgs.append(rs.BearingElement(n=s.node - 1, kxx=s.kxx, kyy=s.kyy, kxy=s.kxy, kyx=s.kyx,
                                      cxx=s.cxx, cyy=s.cyy, cxy=s.cxy, cyx=s.cyx))
    return rs.Rotor(shaft, disks, brgs)
