"""Reduction of the linear rotor to a few modes, keeping the nonlinear support DOFs physical.

Without nonlinear elements: q = Phi eta with the lowest ``n_modes`` undamped, non-rotating modes of
(K_sym, M) (Ritz basis; G, C and the non-symmetric support terms are projected, not dropped).
With nonlinear elements (Craig-Bampton): the x, y DOFs b of their nodes stay physical,
q = [[I, 0], [Psi, Phi_i]] [q_b; eta], Psi = -K_ii^-1 K_ib (static constraint modes) and Phi_i the lowest
fixed-interface modes of (K_ii, M_ii). Reduced matrices are T^T M T etc.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import eigh

from service.physics.beam import X, Y, dof
from service.physics.model import SystemModel


@dataclass
class Reduced:
    T: np.ndarray  # (n_full, r) basis
    M: np.ndarray
    K: np.ndarray
    C: np.ndarray
    G: np.ndarray
    boundary: np.ndarray  # full DOF indices kept physical (first len(boundary) reduced coords)
    f_max_hz: float  # highest undamped frequency of the reduced basis


def _modes(K: np.ndarray, M: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    Ks = 0.5 * (K + K.T)
    shift = 1e-6 * np.trace(Ks) / max(np.trace(M), 1e-30)
    w2, V = eigh(Ks + shift * M, M, subset_by_index=[0, min(n, K.shape[0]) - 1])
    return np.maximum(w2 - shift, 0.0), V


def reduce_model(model: SystemModel, n_modes: int = 12) -> Reduced:
    """Reduced-order model of ``model`` (see module docstring)."""
    n = model.n
    nodes = sorted({e.node for e in model.nonlinear})
    b = np.array([dof(nd, w) for nd in nodes for w in (X, Y)], dtype=int)
    if len(b) == 0:
        w2, T = _modes(model.K, model.M, n_modes)
    else:
        i = np.setdiff1d(np.arange(n), b)
        Kii = model.K[np.ix_(i, i)]
        Kib = model.K[np.ix_(i, b)]
        try:
            Psi = -np.linalg.solve(Kii, Kib)
        except np.linalg.LinAlgError:
            Psi = -np.linalg.lstsq(Kii, Kib, rcond=None)[0]
        w2, Phi = _modes(Kii, model.M[np.ix_(i, i)], n_modes)
        T = np.zeros((n, len(b) + Phi.shape[1]))
        T[b, : len(b)] = np.eye(len(b))
        T[np.ix_(i, np.arange(len(b)))] = Psi
        T[np.ix_(i, np.arange(len(b), T.shape[1]))] = Phi
    Mr = T.T @ model.M @ T
    Kr = T.T @ model.K @ T
    wr2 = eigh(0.5 * (Kr + Kr.T) + 1e-9 * np.trace(Kr) / np.trace(Mr) * Mr, Mr, eigvals_only=True)
    return Reduced(T=T, M=Mr, K=Kr, C=T.T @ model.C @ T, G=T.T @ model.G @ T, boundary=b,
                   f_max_hz=float(np.sqrt(max(wr2.max(), 0.0)) / (2 * np.pi)))
