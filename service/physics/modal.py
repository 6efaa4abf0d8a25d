"""Eigenvalues vs speed (Campbell) and unbalance response (Bode) of the linearised rotor.

State form of M q'' + C(Omega) q' + K q = F:  z' = A z, A = [[0, I], [-M^-1 K, -M^-1 C(Omega)]].
For an eigenvalue s = -sigma + j omega_d: f_d = omega_d / (2 pi) [Hz], zeta = sigma / |s|.
Whirl direction from the eigenvector's x, y parts (X, Y) at all nodes: forward when
sum |X + jY|^2 > sum |X - jY|^2 (the orbit turns with the spin, from x towards y).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.physics.beam import DOF_PER_NODE, X, Y, dof
from service.physics.model import SystemModel, build_model, linearised_matrices


@dataclass
class Campbell:
    speed_rpm: np.ndarray  # (n_speeds,)
    freq_hz: np.ndarray  # (n_speeds, n_modes) damped natural frequencies, ascending
    zeta: np.ndarray  # (n_speeds, n_modes) damping ratios (negative: unstable)
    forward: np.ndarray  # (n_speeds, n_modes) bool, forward whirl
    real: np.ndarray  # (n_speeds, n_modes) Re(s) [1/s]
    x_share: np.ndarray | None = None  # (n_speeds, n_modes) fraction of the translational motion along x

    def to_dict(self) -> dict:
        return {
            "speed_rpm": self.speed_rpm.tolist(),
            "freq_hz": self.freq_hz.tolist(),
            "zeta": self.zeta.tolist(),
            "whirl": [["forward" if f else "backward" for f in row] for row in self.forward],
            "real_per_s": self.real.tolist(),
            "x_share": None if self.x_share is None else self.x_share.tolist(),
            "units": {"speed_rpm": "rpm", "freq_hz": "Hz", "zeta": "-", "real_per_s": "1/s"},
        }

    def mode(self, k: int, whirl: str = "forward") -> np.ndarray:
        """k-th (0-based) frequency [Hz] of the given whirl direction at each speed (nan if absent)."""
        out = np.full(len(self.speed_rpm), np.nan)
        want = whirl == "forward"
        for i in range(len(self.speed_rpm)):
            f = self.freq_hz[i][self.forward[i] == want]
            if len(f) > k:
                out[i] = f[k]
        return out


def eigen(M: np.ndarray, C: np.ndarray, K: np.ndarray, n_modes: int | None = None, f_min: float = 1e-3):
    """Eigenvalues s (Im > 0, ascending in Im) and displacement eigenvectors of (M, C, K)."""
    n = M.shape[0]
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ K, -Minv @ C]])
    s, V = np.linalg.eig(A)
    keep = s.imag > 2 * np.pi * f_min
    s, V = s[keep], V[:n, keep]
    order = np.argsort(s.imag)
    s, V = s[order], V[:, order]
    if n_modes is not None:
        s, V = s[:n_modes], V[:, :n_modes]
    return s, V


def whirl_forward(V: np.ndarray) -> np.ndarray:
    """Forward (True) / backward whirl of each displacement eigenvector column."""
    Xc = V[X::DOF_PER_NODE]
    Yc = V[Y::DOF_PER_NODE]
    fwd = np.sum(np.abs(Xc + 1j * Yc) ** 2, axis=0)
    bwd = np.sum(np.abs(Xc - 1j * Yc) ** 2, axis=0)
    return fwd > bwd


def x_share(V: np.ndarray) -> np.ndarray:
    """Fraction sum|X|^2 / sum(|X|^2 + |Y|^2) of each mode (1: horizontal, 0: vertical, 0.5: circular)."""
    ex = np.sum(np.abs(V[X::DOF_PER_NODE]) ** 2, axis=0)
    ey = np.sum(np.abs(V[Y::DOF_PER_NODE]) ** 2, axis=0)
    return ex / (ex + ey)


def campbell(rig="seed-a", speeds_rpm=None, *, rpm_max: float = 7000.0, n_speeds: int = 29, n_modes: int = 8,
             faults=()) -> Campbell:
    """Damped natural frequencies, damping ratios and whirl of the lowest ``n_modes`` modes vs speed.

    Nonlinear supports are linearised about the static equilibrium at each speed.
    """
    model = rig if isinstance(rig, SystemModel) else build_model(rig, faults)
    sp = np.linspace(0.0, rpm_max, n_speeds) if speeds_rpm is None else np.atleast_1d(np.asarray(speeds_rpm, float))
    F = np.full((len(sp), n_modes), np.nan)
    Z = np.full_like(F, np.nan)
    R = np.full_like(F, np.nan)
    W = np.zeros(F.shape, bool)
    XS = np.full_like(F, np.nan)
    for i, rpm in enumerate(sp):
        om = rpm * 2 * np.pi / 60
        M, C, K = linearised_matrices(model, om)
        s, V = eigen(M, C, K, n_modes)
        m = len(s)
        F[i, :m] = s.imag / (2 * np.pi)
        Z[i, :m] = -s.real / np.abs(s)
        R[i, :m] = s.real
        W[i, :m] = whirl_forward(V)
        XS[i, :m] = x_share(V)
    return Campbell(sp, F, Z, W, R, XS)


def unbalance_response(rig="seed-a", speeds_rpm=None, *, node: int | None = None, faults=(), rpm_max: float = 7000.0,
                       n_speeds: int = 141):
    """Steady 1X response (Bode) to the model's unbalance: complex amplitudes X, Y [m] at ``node``.

    Solves (K + j Omega C(Omega) - Omega^2 M) Q = Omega^2 (U1c - j U1s) for the forward unbalance
    force m e Omega^2 (cos(Omega t + a), sin(Omega t + a)); x(t) = Re(X exp(j Omega t)).
    Returns (speed_rpm, X, Y).
    """
    model = rig if isinstance(rig, SystemModel) else build_model(rig, faults)
    node = model.probe_node if node is None else node
    sp = np.linspace(0.0, rpm_max, n_speeds) if speeds_rpm is None else np.atleast_1d(np.asarray(speeds_rpm, float))
    Xs = np.zeros(len(sp), complex)
    Ys = np.zeros(len(sp), complex)
    for i, rpm in enumerate(sp):
        om = rpm * 2 * np.pi / 60
        M, C, K = linearised_matrices(model, om)
        Q = np.linalg.solve(K + 1j * om * C - om**2 * M, om**2 * (model.U1c - 1j * model.U1s))
        Xs[i], Ys[i] = Q[dof(node, X)], Q[dof(node, Y)]
    return sp, Xs, Ys
