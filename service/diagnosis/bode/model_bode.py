"""The FE rotor model's 1X influence (Bode) and poles, nominal, calibrated or extended.

The model is reduced once per rig to a Ritz basis (:class:`Basis`) in which every parameter
below acts linearly, so that hundreds of speeds and parameter trials stay cheap.

Steady unbalance response of the linear model (as :func:`service.physics.unbalance_response`):

    (K + j W (C + W G) - W^2 M) Q = W^2 f_d,   f_d = e_x - j e_y at the disk's node,

for a unit forward unbalance (1 kg m at angle 0) on disk d; a complex unbalance u = m e exp(j a)
scales it (the force m e W^2 (cos(W t + a), sin(W t + a)) is linear in u). Returned per speed,
output DOF (x and y of each output node) and disk: h[i, o, d] [m / (kg m)].

Parameters of the model (:class:`ModelParams`), nothing else is changed from the rig file:
  stiffness_scale  shaft Young's and shear modulus x s (the first bending frequency x ~sqrt(s));
  zeta             modal damping ratio added to every retained mode, C_r += diag(2 zeta w_i)
                   (None: the rig's own damping only);
  extension        one catalog candidate that changes the linear model:
                   "support_anisotropy": ratio = k1 / k2 of every support along its principal
                   axes, the first at ``angle`` [rad] from the probe's x (default 0: kxx / kyy),
                   and k_scale, the supports' stiffness level (the rig's bearing stiffness is a
                   nominal guess);
                   "preload": a directional spring k [N/m] at ``node`` along ``angle`` [rad] (the
                   preload frame's stiffness; its static force does not change a linear 1X).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.linalg import eigh

from service.physics import build_model, load_rig
from service.physics.beam import X, Y, dof
from service.physics.modal import eigen, whirl_forward, x_share
from service.physics.reduce import reduce_model

__all__ = ["LINEAR_EXTENSIONS", "Basis", "LinearModel", "ModelParams", "basis_for", "influence", "model_for", "poles",
           "swept_influence"]

LINEAR_EXTENSIONS = ("support_anisotropy", "preload")
N_MODES = 16  # retained undamped modes (the 16th is far above 5000 rpm on rk4)


@dataclass(frozen=True)
class ModelParams:
    stiffness_scale: float = 1.0
    zeta: float | None = None
    extension: str = "none"
    ext: tuple = ()  # sorted (name, value) pairs of the extension's parameters

    @property
    def ext_params(self) -> dict:
        return dict(self.ext)

    def with_ext(self, extension: str, **params) -> ModelParams:
        return replace(self, extension=extension, ext=tuple(sorted(params.items())))

    def to_dict(self) -> dict:
        return {"stiffness_scale": self.stiffness_scale, "zeta": self.zeta, "extension": self.extension,
                "parameters": self.ext_params}


@dataclass
class LinearModel:
    """Reduced linear model q = T eta (Ritz basis of :class:`Basis`)."""
    T: np.ndarray
    M: np.ndarray
    C: np.ndarray
    G: np.ndarray
    K: np.ndarray
    params: ModelParams


@dataclass
class Basis:
    """Everything of a rig's model that the parameters change linearly, projected once.

    K(p) = s K_shaft + k_scale (a K_sx + b K_sy + c K_sxy) + k e e^T (spring at a node), with
    (a, b, c) the supports' stiffness tensor R(angle) diag(sqrt(ratio), 1 / sqrt(ratio)) R^T
    (xx, yy, xy) and K_sxy the x-y coupling at the supports' DOFs, scaled like the nominal supports:
    the shaft stiffness is linear in E when G scales with it (the shear parameter is unchanged),
    the supports' in their coefficients. The Ritz basis: the lowest N_MODES undamped modes of the
    nominal model plus the static deflections under unit forces at the support nodes and at
    mid-span (so that soft supports and a mid-span spring stay representable), M-orthonormalised.
    """
    rig: object
    T: np.ndarray
    M: np.ndarray
    C: np.ndarray
    G: np.ndarray
    K_shaft: np.ndarray
    K_sx: np.ndarray
    K_sy: np.ndarray
    K_sxy: np.ndarray  # unit x-y coupling at the supports (sqrt(kxx kyy) at ix-iy and iy-ix): rotated axes
    K_rest: np.ndarray
    w1: float  # nominal first undamped frequency [rad/s]


_BASES: dict = {}


def basis_for(rig) -> Basis:
    """The (cached) :class:`Basis` of ``rig`` (name, path or Rig)."""
    if isinstance(rig, str) and ("name", rig) in _BASES:  # a shipped rig by name: no TOML re-read
        return _BASES[("name", rig)]
    r = load_rig(rig)
    key = (r.name, r.source, hash(r))
    if key in _BASES:
        return _BASES[key]
    m1 = build_model(r)
    m2 = build_model(r.with_(E=2 * r.E, G=2 * r.G))
    K_shaft = m2.K - m1.K
    n = m1.n
    K_sx, K_sy, K_sxy = np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, n))
    for sp in r.supports:
        if sp.kind != "linear":
            continue
        ix, iy = dof(sp.node, X), dof(sp.node, Y)
        K_sx[ix, ix] += sp.kxx
        K_sy[iy, iy] += sp.kyy
        K_sx[ix, iy] += sp.kxy
        K_sy[iy, ix] += sp.kyx
        k0 = math.sqrt(max(sp.kxx, 0.0) * max(sp.kyy, 0.0))
        K_sxy[ix, iy] += k0
        K_sxy[iy, ix] += k0
    K_rest = m1.K - K_shaft - K_sx - K_sy
    red = reduce_model(m1, n_modes=N_MODES)
    z = r.node_z()
    zs = [z[sp.node - 1] for sp in r.supports]
    mid = int(np.argmin(np.abs(z - 0.5 * (min(zs) + max(zs))))) + 1
    loads = np.zeros((n, 0))
    for nd in sorted({sp.node for sp in r.supports} | {mid}):
        e = np.zeros((n, 2))
        e[dof(nd, X), 0] = 1.0
        e[dof(nd, Y), 1] = 1.0
        loads = np.column_stack([loads, np.linalg.solve(m1.K, e)])
    V = np.column_stack([red.T, loads])
    V = V / np.sqrt(np.einsum("ij,ik,kj->j", V, m1.M, V))  # unit modal mass per column first
    # M-orthonormalise (Cholesky of the Gram matrix; drop near-dependent columns)
    Gm = V.T @ m1.M @ V
    w, U = np.linalg.eigh(0.5 * (Gm + Gm.T))
    keep = w > 1e-10 * w.max()
    T = V @ (U[:, keep] / np.sqrt(w[keep]))
    w1 = float(np.sqrt(max(np.min(np.diag(red.K) / np.diag(red.M)), 0.0)))

    def pr(A):
        return T.T @ A @ T

    b = Basis(rig=r, T=T, M=pr(m1.M), C=pr(m1.C), G=pr(m1.G), K_shaft=pr(K_shaft), K_sx=pr(K_sx),
              K_sy=pr(K_sy), K_sxy=pr(K_sxy), K_rest=pr(K_rest), w1=w1)
    _BASES[key] = b
    if isinstance(rig, str) and not Path(rig).suffix:
        _BASES[("name", rig)] = b
    return b


def support_tensor(k_scale: float, ratio: float, angle: float) -> tuple[float, float, float]:
    """(xx, yy, xy) of R diag(k1, k2) R^T, k1 = k_scale sqrt(ratio) along ``angle`` [rad] from x
    and k2 = k_scale / sqrt(ratio) across it: a support whose principal axes are not the probes'
    (probes mounted at +-45 deg, API 670, see the two modes of a split mixed in one probe)."""
    k1, k2 = k_scale * math.sqrt(ratio), k_scale / math.sqrt(ratio)
    c, s = math.cos(angle), math.sin(angle)
    return k1 * c * c + k2 * s * s, k1 * s * s + k2 * c * c, (k1 - k2) * s * c


def model_for(rig, p: ModelParams = ModelParams()) -> LinearModel:
    """Reduced model of ``rig`` (name, path or Rig) with the parameters ``p`` applied."""
    b = basis_for(rig)
    s = float(p.stiffness_scale)
    if not s > 0:
        raise ValueError("stiffness_scale must be positive")
    e = p.ext_params
    kx = ky = 1.0
    kxy = 0.0
    K = s * b.K_shaft + b.K_rest
    if p.extension == "support_anisotropy":
        ks, q, ang = float(e.get("k_scale", 1.0)), float(e["ratio"]), float(e.get("angle", 0.0))
        if not (ks > 0 and q > 0 and math.isfinite(ang)):
            raise ValueError("support_anisotropy: ratio and k_scale must be positive, angle finite")
        kx, ky, kxy = support_tensor(ks, q, ang)
    elif p.extension == "preload":
        k, ang, nd = float(e["k"]), float(e["angle"]), int(e["node"])
        if not k >= 0:
            raise ValueError("preload: k must be >= 0")
        v = math.cos(ang) * b.T[dof(nd, X)] + math.sin(ang) * b.T[dof(nd, Y)]
        K = K + k * np.outer(v, v)
    elif p.extension != "none":
        raise ValueError(f"extension {p.extension!r} is not a linear 1X extension ({', '.join(LINEAR_EXTENSIONS)})")
    K = K + kx * b.K_sx + ky * b.K_sy + kxy * b.K_sxy
    C = b.C.copy()
    if p.zeta is not None:
        # modal damping zeta on the undamped modes of the reduced (M, K): C += M Phi diag(2 zeta w) Phi^T M
        w2, Phi = eigh(0.5 * (K + K.T), b.M)
        w = np.sqrt(np.maximum(w2, 0.0))
        MP = b.M @ Phi
        C = C + MP @ np.diag(2 * float(p.zeta) * w) @ MP.T
    return LinearModel(T=b.T, M=b.M, C=C, G=b.G, K=K, params=p)


def influence(model: LinearModel, speeds_rpm, out_nodes, disk_nodes) -> np.ndarray:
    """h[i, o, d]: complex 1X [m] at output DOF o (x, y of each of ``out_nodes``, in that order) per
    unit forward unbalance [kg m] at angle 0 on ``disk_nodes[d]``, at speeds_rpm[i] [rpm]."""
    W = np.atleast_1d(np.asarray(speeds_rpm, float)) * math.pi / 30
    n = model.T.shape[0]
    F = np.zeros((n, len(disk_nodes)), complex)
    for d, nd in enumerate(disk_nodes):
        F[dof(nd, X), d] = 1.0
        F[dof(nd, Y), d] = -1j
    rows = [dof(nd, a) for nd in out_nodes for a in (X, Y)]
    Fr = model.T.T @ F
    A = (model.K[None] + 1j * W[:, None, None] * (model.C[None] + W[:, None, None] * model.G[None])
         - (W**2)[:, None, None] * model.M[None])
    eta = np.linalg.solve(A, (W**2)[:, None, None] * Fr[None])
    return model.T[rows] @ eta


def poles(model: LinearModel, rpm: float, n_modes: int = 4) -> list[dict]:
    """Lowest ``n_modes`` poles at ``rpm``: f [Hz] (damped), rpm, zeta, whirl, share of x motion."""
    om = rpm * math.pi / 30
    s, V = eigen(model.M, model.C + om * model.G, model.K, n_modes)
    full = model.T @ V
    fwd, xs = whirl_forward(full), x_share(full)
    return [{"f_hz": float(s[k].imag / (2 * np.pi)), "rpm": float(s[k].imag / (2 * np.pi) * 60),
             "zeta": float(-s[k].real / abs(s[k])), "whirl": "forward" if fwd[k] else "backward",
             "x_share": float(xs[k])} for k in range(len(s))]


def swept_influence(model: LinearModel, grid, out_node: int, disk_nodes, rpm_ref: float,
                    f_cut_hz: float | None = None) -> np.ndarray:
    """Per-revolution 1X at the x DOF of ``out_node`` along a measured sweep (:mod:`sweep`).

    State form z' = A z + B f(t) of the model at ``rpm_ref`` (gyroscopic matrix frozen there),
    diagonalised, A = V diag(lambda) V^-1; modes with |Im lambda| below ``f_cut_hz`` (default:
    twice the sweep's top speed) are integrated exactly, the others enter quasi-statically
    (their steady gain -c_k b_k / lambda_k times the force). The force of a unit unbalance on
    disk d is f(t) (e_x - j e_y) with f = (W^2 - j W') exp(j phi); the physical response is the real
    part. Returns (n_rev, 2 len(disks)) columns: the 1X per unit Re u_d and per unit Im u_d.
    """
    from service.diagnosis.bode.sweep import first_order, per_rev_1x

    om = rpm_ref * math.pi / 30
    M, C, K = model.M, model.C + om * model.G, model.K
    m = M.shape[0]
    Mi = np.linalg.inv(M)
    A = np.block([[np.zeros((m, m)), np.eye(m)], [-Mi @ K, -Mi @ C]])
    lam, V = np.linalg.eig(A)
    Vi = np.linalg.inv(V)
    out = model.T[dof(out_node, X)] @ V[:m]
    cut = 2 * np.pi * (f_cut_hz if f_cut_hz is not None else 2 * float(np.max(grid.omega)) / (2 * np.pi))
    keep = np.abs(lam.imag) < cut
    f = grid.force()
    cols = []
    for nd in disk_nodes:
        b = Vi @ np.concatenate([np.zeros(m), Mi @ (model.T[dof(nd, X)] - 1j * model.T[dof(nd, Y)])])
        z = np.sum((out * b / -lam)[~keep]) * f
        for k in np.flatnonzero(keep):
            z = z + out[k] * first_order(lam[k], b[k] * f, grid.h)
        B = per_rev_1x(grid, np.array([z.real, -z.imag]))
        cols += [B[0], B[1]]
    return np.column_stack(cols)
