"""Rig + malfunctions -> the equations of motion (seed eq. 1-5 with support and fault terms).

    M q'' + (C + Omega G) q' + K q = F0 + F_1X(t) + F_2X(t) + F_noise(t) + sum_e B_e g_e(B_e^T q, B_e^T q', Omega)

with the linear supports inside K and C, and the nonlinear elements g_e (fluid films, loose supports,
rub contacts; :mod:`service.physics.bearings`) acting on the x, y DOFs of their node.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from service.physics import bearings as brg
from service.physics.assembly import ModelDraft, NonlinearElement
from service.physics.beam import X, Y, dof
from service.physics.faults import LOAD, Fault, as_faults
from service.physics.rig import Rig, load_rig

__all__ = ["NonlinearElement", "SystemModel", "build_model", "linearised_matrices", "nonlinear_forces", "static_equilibrium"]


@dataclass
class SystemModel:
    rig: Rig
    faults: tuple[Fault, ...]
    M: np.ndarray
    K: np.ndarray
    C: np.ndarray
    G: np.ndarray
    F0: np.ndarray  # static force [N]
    U1c: np.ndarray  # 1X unbalance vectors (see transient.forcing) [kg m]
    U1s: np.ndarray
    W2c: np.ndarray  # 2X force vectors [N]
    W2s: np.ndarray
    nonlinear: list[NonlinearElement] = field(default_factory=list)
    probe_node: int = 15
    noise_node: int = 6

    @property
    def n(self) -> int:
        return self.M.shape[0]


def build_model(rig: Rig | str, faults=()) -> SystemModel:
    """Assemble the full-order model of ``rig`` with ``faults`` (fault instances of
    :mod:`service.physics.faults`, 'name:k=v' texts or dicts): each fault stamps itself on the draft,
    support faults (replace, then edit) before the supports are assembled, loads after, in the
    given order within a stage."""
    rig = load_rig(rig)
    faults = as_faults(faults)
    draft = ModelDraft.of(rig)
    for f in sorted(faults, key=lambda f: f.stage):  # stable: the given order within a stage
        if f.stage == LOAD and not draft.assembled:
            draft.assemble()
        f.stamp(draft)
    if not draft.assembled:
        draft.assemble()
    draft.add_gravity()
    d = draft
    return SystemModel(rig=rig, faults=faults, M=d.M, K=d.K, C=d.C, G=d.G, F0=d.F0, U1c=d.U1c, U1s=d.U1s, W2c=d.W2c, W2s=d.W2s,
                       nonlinear=d.nonlinear, probe_node=rig.probe_node, noise_node=rig.noise_node)


def nonlinear_forces(model: SystemModel, q: np.ndarray, v: np.ndarray, omega: float) -> np.ndarray:
    """Full-order vector of the nonlinear element forces [N] at displacement q, velocity v."""
    F = np.zeros(model.n)
    for e in model.nonlinear:
        ix, iy = dof(e.node, X), dof(e.node, Y)
        fx, fy = brg.element_force(e.kind, e.params, q[ix], q[iy], v[ix], v[iy], omega)
        F[ix] += fx
        F[iy] += fy
    return F


def static_equilibrium(model: SystemModel, omega: float) -> np.ndarray:
    """q0 with K q0 = F0 + g(q0, 0, Omega) (zero if there is no static load)."""
    if not np.any(model.F0):
        return np.zeros(model.n)
    q = np.zeros(model.n)
    for _ in range(50):
        Kt = model.K.copy()
        for e in model.nonlinear:
            idx = [dof(e.node, X), dof(e.node, Y)]
            k, _c = brg.linearised(e.kind, e.params, q[idx[0]], q[idx[1]], omega)
            Kt[np.ix_(idx, idx)] += k
        r = model.F0 + nonlinear_forces(model, q, np.zeros(model.n), omega) - model.K @ q
        try:
            dq = np.linalg.solve(Kt, r)
        except np.linalg.LinAlgError:
            dq = np.linalg.lstsq(Kt, r, rcond=None)[0]
        q += dq
        if np.linalg.norm(dq) <= 1e-10 * max(np.linalg.norm(q), 1e-12):
            break
    return q


def linearised_matrices(model: SystemModel, omega: float,
                        q0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M, C + Omega G + C_nl, K + K_nl) about the static equilibrium at spin ``omega`` [rad/s]."""
    if q0 is None:
        q0 = static_equilibrium(model, omega)
    K = model.K.copy()
    C = model.C + omega * model.G
    for e in model.nonlinear:
        idx = [dof(e.node, X), dof(e.node, Y)]
        k, c = brg.linearised(e.kind, e.params, q0[idx[0]], q0[idx[1]], omega)
        K[np.ix_(idx, idx)] += k
        C[np.ix_(idx, idx)] += c
    return model.M, C, K
