"""Beam finite elements of a rotor: mass, gyroscopic and stiffness matrices (seed eq. 1-5).

Degrees of freedom per node, in this order: ``x``, ``y`` [m] (lateral displacements) and
``ax = dx/dz``, ``ay = dy/dz`` [rad] (slopes in the x-z and y-z planes). The shaft spins at
Omega > 0 about +z (from x towards y). Equation of motion of the free rotor:

    M q'' + (C + Omega G) q' + K q = F

Each bending plane is an Euler-Bernoulli / Timoshenko beam with DOFs (w1, w1', w2, w2'):
translational consistent mass rho A L / 420 [...], rotary inertia rho I / (30 L) [...], stiffness
EI / ((1 + P) L^3) [...] with shear parameter P = 12 EI / (kappa G A L^2) (0: Euler-Bernoulli;
kappa = 6 (1 + nu)^2 / (7 + 12 nu + 4 nu^2) for a hollow/solid circle, Hutchinson's form for solid).
The gyroscopic matrix follows from the polar inertia per length 2 rho I: the x-z rotational
equation receives +2 rho I Omega (dy/dz)' and the y-z one -2 rho I Omega (dx/dz)'. A disk adds m, Id
and, in G, +Ip (ax row, ay column) and -Ip (ay row, ax column).
The shear correction is applied to the stiffness only; the mass keeps its Euler-Bernoulli form
(the shear effect on the mass is of order P^2 and below 0.1 % for this rig's modes of interest).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.physics.rig import Rig

DOF_PER_NODE = 4
X, Y, AX, AY = 0, 1, 2, 3


def dof(node: int, which: int) -> int:
    """Global index of DOF ``which`` (X, Y, AX, AY) of 1-based ``node``."""
    return DOF_PER_NODE * (node - 1) + which


def _pattern_mass(L: float) -> np.ndarray:
    return np.array([[156, 22 * L, 54, -13 * L], [22 * L, 4 * L * L, 13 * L, -3 * L * L],
                     [54, 13 * L, 156, -22 * L], [-13 * L, -3 * L * L, -22 * L, 4 * L * L]]) / 420.0


def _pattern_rot(L: float) -> np.ndarray:
    return np.array([[36, 3 * L, -36, 3 * L], [3 * L, 4 * L * L, -3 * L, -L * L],
                     [-36, -3 * L, 36, -3 * L], [3 * L, -L * L, -3 * L, 4 * L * L]]) / (30.0 * L)


def _pattern_stiff(L: float, P: float) -> np.ndarray:
    return np.array(
        [[12, 6 * L, -12, 6 * L], [6 * L, (4 + P) * L * L, -6 * L, (2 - P) * L * L],
         [-12, -6 * L, 12, -6 * L], [6 * L, (2 - P) * L * L, -6 * L, (4 + P) * L * L]]
    ) / ((1.0 + P) * L**3)


def section_properties(d_out: float, d_in: float = 0.0) -> tuple[float, float]:
    """Area A [m^2] and second moment Isec [m^4] of a (hollow) circle."""
    A = np.pi * (d_out**2 - d_in**2) / 4
    Isec = np.pi * (d_out**4 - d_in**4) / 64
    return A, Isec


def element_matrices(L: float, d_out: float, d_in: float, E: float, G: float, rho: float, shear: bool):
    """Plane element matrices (4x4): translational+rotary mass, gyroscopic pattern, stiffness."""
    A, Isec = section_properties(d_out, d_in)
    if shear:
        nu = E / (2 * G) - 1
        m2 = (d_in / d_out) ** 2
        kappa = 6 * (1 + nu) * (1 + m2) ** 2 / ((7 + 6 * nu) * (1 + m2) ** 2 + (20 + 12 * nu) * m2)
        P = 12 * E * Isec / (kappa * G * A * L * L)
    else:
        P = 0.0
    Me = rho * A * L * _pattern_mass(L) + rho * Isec * _pattern_rot(L)
    Ge = 2 * rho * Isec * _pattern_rot(L)
    Ke = E * Isec * _pattern_stiff(L, P)
    return Me, Ge, Ke


@dataclass
class RotorMatrices:
    """Free-free rotor (shaft + disks) matrices, n = 4 * n_nodes."""

    M: np.ndarray
    G: np.ndarray  # multiply by Omega [rad/s]
    K: np.ndarray
    C: np.ndarray  # shaft material damping (beta K)
    mass: float  # total rotor mass [kg]


def assemble_rotor(rig: Rig) -> RotorMatrices:
    """Assemble shaft elements and disks of ``rig`` (no supports)."""
    n = DOF_PER_NODE * rig.n_nodes
    M = np.zeros((n, n))
    G = np.zeros((n, n))
    K = np.zeros((n, n))
    inner = rig.inner_diameters or (0.0,) * len(rig.lengths)
    total = 0.0
    for e, (L, d, di) in enumerate(zip(rig.lengths, rig.diameters, inner)):
        Me, Ge, Ke = element_matrices(L, d, di, rig.E, rig.G, rig.rho, rig.shear)
        total += rig.rho * section_properties(d, di)[0] * L
        ix = [dof(e + 1, X), dof(e + 1, AX), dof(e + 2, X), dof(e + 2, AX)]
        iy = [dof(e + 1, Y), dof(e + 1, AY), dof(e + 2, Y), dof(e + 2, AY)]
        for idx in (ix, iy):
            M[np.ix_(idx, idx)] += Me
            K[np.ix_(idx, idx)] += Ke
        G[np.ix_(ix, iy)] += Ge
        G[np.ix_(iy, ix)] -= Ge
    for dk in rig.disks:
        for w in (X, Y):
            M[dof(dk.node, w), dof(dk.node, w)] += dk.mass
        for w in (AX, AY):
            M[dof(dk.node, w), dof(dk.node, w)] += dk.Id
        G[dof(dk.node, AX), dof(dk.node, AY)] += dk.Ip
        G[dof(dk.node, AY), dof(dk.node, AX)] -= dk.Ip
        total += dk.mass
    return RotorMatrices(M=M, G=G, K=K, C=rig.damping_beta * K, mass=total)
