"""Rig + malfunctions -> the equations of motion (seed eq. 1-5 with support and fault terms).

    M q'' + (C + Omega G) q' + K q = F0 + F_1X(t) + F_2X(t) + F_noise(t) + sum_e B_e g_e(B_e^T q, B_e^T q', Omega)

with the linear supports inside K and C, and the nonlinear elements g_e (fluid films, loose supports,
rub contacts; :mod:`service.physics.bearings`) acting on the x, y DOFs of their node.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from service.physics import bearings as brg
from service.physics.beam import DOF_PER_NODE, X, Y, assemble_rotor, dof
from service.physics.faults import Fault, as_faults, direction_angle
from service.physics.rig import Rig, Support, load_rig


@dataclass
class NonlinearElement:
    kind: int  # bearings.SHORT, ...
    node: int
    params: np.ndarray  # bearings.N_PARAMS values
    label: str = ""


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


def _fluid_params(s) -> tuple[int, np.ndarray]:
    kind = brg.KIND_CODE[s.kind]
    if kind == brg.HEURISTIC:
        if not s.clearance > 0 and (s.kappa1 or s.kappa2):
            raise ValueError("heuristic bearing with kappa needs a positive clearance")
        return kind, brg.params_vector([s.lam, s.d, s.m_f, s.k0, s.kappa1, s.kappa2, s.clearance or 1.0])
    return kind, brg.params_vector([s.mu, s.D / 2, s.L, s.clearance])


def build_model(rig: Rig | str, faults=()) -> SystemModel:
    """Assemble the full-order model of ``rig`` with ``faults`` (Fault, 'name:k=v' or dict)."""
    rig = load_rig(rig)
    faults = as_faults(faults)
    rm = assemble_rotor(rig)
    M, K, C, G = rm.M.copy(), rm.K.copy(), rm.C.copy(), rm.G.copy()
    n = M.shape[0]
    F0 = np.zeros(n)
    U1c, U1s, W2c, W2s = (np.zeros(n) for _ in range(4))
    nonlinear: list[NonlinearElement] = []
    supports = list(rig.supports)

    def node_ok(v, what):
        v = int(v)
        if not 1 <= v <= rig.n_nodes:
            raise ValueError(f"fault {what}: node {v} outside 1..{rig.n_nodes}")
        return v

    for f in faults:  # replacements of supports first
        if f.name == "oil_whirl":
            nd = node_ok(f.get("node"), f.name)
            model = str(f.get("model"))
            if model not in ("short", "long", "heuristic"):
                raise ValueError(f"oil_whirl: model must be short, long or heuristic, not {model!r}")
            new = Support(node=nd, kind=model, clearance=float(f.get("clearance")), mu=float(f.get("mu")), L=float(f.get("L")), D=float(f.get("D")),
                          lam=float(f.get("lam")), d=float(f.get("d")), m_f=float(f.get("m_f")), k0=float(f.get("k0")),
                          kappa1=float(f.get("kappa1")), kappa2=float(f.get("kappa2")))
            supports = [s for s in supports if s.node != nd] + [new]
    aniso = [f for f in faults if f.name == "support_anisotropy"]
    loose = {node_ok(f.get("node"), f.name): f for f in faults if f.name == "looseness"}
    for s in supports:
        ix, iy = dof(s.node, X), dof(s.node, Y)
        if s.kind == "linear":
            kxx, kyy = s.kxx, s.kyy
            for f in aniso:
                if int(f.get("node")) in (0, s.node):
                    r = float(f.get("ratio"))
                    if not r > 0:
                        raise ValueError("support_anisotropy: ratio must be positive")
                    kxx, kyy = kxx * math.sqrt(r), kyy / math.sqrt(r)
            if s.node in loose:
                f = loose.pop(s.node)
                kr, gap = float(f.get("k_ratio")), float(f.get("gap"))
                if not (0 <= kr <= 1 and gap >= 0):
                    raise ValueError("looseness: need 0 <= k_ratio <= 1 and gap >= 0")
                nonlinear.append(NonlinearElement(brg.LOOSE, s.node, brg.params_vector([kxx, kyy, kr, gap, int(f.get("axes"))]), "looseness"))
                kxx = kyy = 0.0
            K[np.ix_([ix, iy], [ix, iy])] += [[kxx, s.kxy], [s.kyx, kyy]]
            C[np.ix_([ix, iy], [ix, iy])] += [[s.cxx, s.cxy], [s.cyx, s.cyy]]
        else:
            kind, p = _fluid_params(s)
            nonlinear.append(NonlinearElement(kind, s.node, p, s.kind))
            if kind == brg.HEURISTIC:
                M[ix, ix] += s.m_f
                M[iy, iy] += s.m_f
    if loose:
        raise ValueError(f"looseness at node(s) {sorted(loose)}: there is no linear support there")

    def add_unbalance(node, me, ph):
        ix, iy = dof(node, X), dof(node, Y)
        U1c[ix] += me * math.cos(ph)
        U1c[iy] += me * math.sin(ph)
        U1s[ix] += -me * math.sin(ph)
        U1s[iy] += me * math.cos(ph)

    for u in rig.unbalances:
        add_unbalance(u.node, u.mass * u.radius, u.phase)
    for f in faults:
        if f.name == "unbalance":
            add_unbalance(node_ok(f.get("node"), f.name), float(f.get("mass")) * float(f.get("radius")), float(f.get("phase")))
        elif f.name == "preload":
            nd = node_ok(f.get("node"), f.name)
            a = direction_angle(f.get("direction"))
            e = np.array([math.cos(a), math.sin(a)])
            idx = [dof(nd, X), dof(nd, Y)]
            F0[idx] += float(f.get("force")) * e
            K[np.ix_(idx, idx)] += float(f.get("k")) * np.outer(e, e)
        elif f.name == "rub":
            nd = node_ok(f.get("node"), f.name)
            p = brg.params_vector([float(f.get("k_contact")), float(f.get("mu")), float(f.get("clearance")), float(f.get("angle")), float(f.get("annular"))])
            nonlinear.append(NonlinearElement(brg.RUB, nd, p, "rub"))
        elif f.name == "misalignment":
            nd = node_ok(f.get("node"), f.name)
            F, ph = float(f.get("force")), float(f.get("phase"))
            ix, iy = dof(nd, X), dof(nd, Y)
            W2c[ix] += F * math.cos(ph)
            W2c[iy] += F * math.sin(ph)
            W2s[ix] += -F * math.sin(ph)
            W2s[iy] += F * math.cos(ph)
            a = direction_angle(f.get("direction"))
            F0[[ix, iy]] += float(f.get("static")) * np.array([math.cos(a), math.sin(a)])
    if rig.gravity:
        ey = np.zeros(n)
        ey[Y::DOF_PER_NODE] = 1.0
        F0 -= rig.gravity * (M @ ey)
    return SystemModel(rig=rig, faults=faults, M=M, K=K, C=C, G=G, F0=F0, U1c=U1c, U1s=U1s, W2c=W2c, W2s=W2s,
                       nonlinear=nonlinear, probe_node=rig.probe_node, noise_node=rig.noise_node)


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


def linearised_matrices(model: SystemModel, omega: float, q0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
