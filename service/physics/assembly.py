"""The model being assembled: what a rig and its malfunctions stamp their terms into.

:class:`ModelDraft` holds the supports (still editable), the full-order matrices M, K, C, G, the
static force F0 [N], the 1X unbalance vectors U1c, U1s [kg m], the 2X force vectors W2c, W2s [N]
and the nonlinear elements, and offers the few stamping operations the malfunctions of
:mod:`service.physics.faults` need. Assembly runs in three steps (see ``model.build_model``):

1. support stage: malfunctions replace or modify supports (``replace_support``, ``edit_linear``,
   ``loosen``);
2. ``assemble()``: the supports go into K and C (or become nonlinear elements), then the rig's own
   unbalances into U1c, U1s;
3. load stage: malfunctions add forces, stiffness and contact elements; ``add_gravity()`` last.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from service.physics import bearings as brg
from service.physics.beam import DOF_PER_NODE, X, Y, assemble_rotor, dof
from service.physics.rig import Rig, Support


@dataclass
class NonlinearElement:
    kind: int  # bearings.SHORT, ...
    node: int
    params: np.ndarray  # bearings.N_PARAMS values
    label: str = ""


def _fluid_params(s: Support) -> tuple[int, np.ndarray]:
    kind = brg.KIND_CODE[s.kind]
    if kind == brg.HEURISTIC:
        if not s.clearance > 0 and (s.kappa1 or s.kappa2):
            raise ValueError("heuristic bearing with kappa needs a positive clearance")
        return kind, brg.params_vector([s.lam, s.d, s.m_f, s.k0, s.kappa1, s.kappa2, s.clearance or 1.0])
    return kind, brg.params_vector([s.mu, s.D / 2, s.L, s.clearance])


@dataclass
class ModelDraft:
    rig: Rig
    M: np.ndarray
    K: np.ndarray
    C: np.ndarray
    G: np.ndarray
    F0: np.ndarray
    U1c: np.ndarray
    U1s: np.ndarray
    W2c: np.ndarray
    W2s: np.ndarray
    supports: list[Support]
    loose: dict = field(default_factory=dict)  # node -> (k_ratio, gap [m], axes) of a loosened linear support
    nonlinear: list[NonlinearElement] = field(default_factory=list)
    assembled: bool = False

    @classmethod
    def of(cls, rig: Rig) -> ModelDraft:
        """The bare rotor of ``rig`` (shaft + disks, no supports yet)."""
        rm = assemble_rotor(rig)
        n = rm.M.shape[0]
        z = [np.zeros(n) for _ in range(5)]
        return cls(rig, rm.M.copy(), rm.K.copy(), rm.C.copy(), rm.G.copy(), *z, supports=list(rig.supports))

    @property
    def n(self) -> int:
        return self.M.shape[0]

    def node(self, v: int, what: str) -> int:
        """``v`` checked against the rig's 1..n_nodes (error names the fault ``what``)."""
        v = int(v)
        if not 1 <= v <= self.rig.n_nodes:
            raise ValueError(f"fault {what}: node {v} outside 1..{self.rig.n_nodes}")
        return v

    def _support_stage(self, what: str) -> None:
        if self.assembled:
            raise RuntimeError(f"fault {what}: supports are already assembled (support faults stamp first)")

    def _load_stage(self, what: str) -> None:
        if not self.assembled:
            raise RuntimeError(f"fault {what}: loads stamp after the supports are assembled")

    # --- support stage
    def replace_support(self, new: Support, what: str) -> None:
        """Put ``new`` in place of the support at its node (appended last, as the element order)."""
        self._support_stage(what)
        self.supports = [s for s in self.supports if s.node != new.node] + [new]

    def edit_linear(self, node: int, fn, what: str) -> int:
        """Replace each linear support at ``node`` (0: every one) by ``fn(support)``; returns how many."""
        self._support_stage(what)
        hit = 0
        for i, s in enumerate(self.supports):
            if s.kind == "linear" and node in (0, s.node):
                self.supports[i] = fn(s)
                hit += 1
        return hit

    def loosen(self, node: int, k_ratio: float, gap: float, axes: int, what: str) -> None:
        """Make the linear support at ``node`` piecewise (bearings.LOOSE) when it is assembled."""
        self._support_stage(what)
        if not any(s.kind == "linear" and s.node == node for s in self.supports):
            raise ValueError(f"looseness at node(s) [{node}]: there is no linear support there")
        self.loose[node] = (k_ratio, gap, axes)

    def assemble(self) -> None:
        """Supports into K, C (linear) or nonlinear elements (fluid films, loose supports); then the
        rig's unbalances."""
        self._support_stage("assemble")
        for s in self.supports:
            ix, iy = dof(s.node, X), dof(s.node, Y)
            if s.kind == "linear":
                kxx, kyy = s.kxx, s.kyy
                if s.node in self.loose:
                    kr, gap, axes = self.loose[s.node]
                    self.nonlinear.append(NonlinearElement(brg.LOOSE, s.node, brg.params_vector([kxx, kyy, kr, gap, int(axes)]),
                                                           "looseness"))
                    kxx = kyy = 0.0
                self.K[np.ix_([ix, iy], [ix, iy])] += [[kxx, s.kxy], [s.kyx, kyy]]
                self.C[np.ix_([ix, iy], [ix, iy])] += [[s.cxx, s.cxy], [s.cyx, s.cyy]]
            else:
                kind, p = _fluid_params(s)
                self.nonlinear.append(NonlinearElement(kind, s.node, p, s.kind))
                if kind == brg.HEURISTIC:
                    self.M[ix, ix] += s.m_f
                    self.M[iy, iy] += s.m_f
        self.assembled = True
        for u in self.rig.unbalances:
            self.add_unbalance(u.node, u.mass * u.radius, u.phase, "rig")

    # --- load stage
    def add_unbalance(self, node: int, me: float, phase: float, what: str) -> None:
        """1X rotating force of an unbalance m e [kg m] at ``phase`` [rad] (see transient.forcing)."""
        self._load_stage(what)
        ix, iy = dof(node, X), dof(node, Y)
        self.U1c[ix] += me * math.cos(phase)
        self.U1c[iy] += me * math.sin(phase)
        self.U1s[ix] += -me * math.sin(phase)
        self.U1s[iy] += me * math.cos(phase)

    def add_2x_force(self, node: int, force: float, phase: float, what: str) -> None:
        """Rotating 2X force ``force`` [N] (cos(2 phi + phase), sin(2 phi + phase)) at ``node``."""
        self._load_stage(what)
        ix, iy = dof(node, X), dof(node, Y)
        self.W2c[ix] += force * math.cos(phase)
        self.W2c[iy] += force * math.sin(phase)
        self.W2s[ix] += -force * math.sin(phase)
        self.W2s[iy] += force * math.cos(phase)

    def add_static_force(self, node: int, force: float, angle: float, what: str) -> None:
        """Static radial force ``force`` [N] at ``angle`` [rad] from x towards y."""
        self._load_stage(what)
        self.F0[[dof(node, X), dof(node, Y)]] += force * np.array([math.cos(angle), math.sin(angle)])

    def add_directional_stiffness(self, node: int, k: float, angle: float, what: str) -> None:
        """Spring ``k`` [N/m] acting along ``angle`` [rad]: K += k e e^T at ``node``."""
        self._load_stage(what)
        e = np.array([math.cos(angle), math.sin(angle)])
        idx = [dof(node, X), dof(node, Y)]
        self.K[np.ix_(idx, idx)] += k * np.outer(e, e)

    def add_element(self, el: NonlinearElement, what: str) -> None:
        self._load_stage(what)
        self.nonlinear.append(el)

    def add_gravity(self) -> None:
        """F0 -= g M e_y (gravity along -y) when the rig has it."""
        if self.rig.gravity:
            ey = np.zeros(self.n)
            ey[Y::DOF_PER_NODE] = 1.0
            self.F0 -= self.rig.gravity * (self.M @ ey)

