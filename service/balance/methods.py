"""Two-plane unbalance from 1X vectors by influence coefficients: nominal, extended, empirical.

Per condition and dwell speed the averaged response r (4 probes, complex [m]) is modelled as

    r = H(W) U + e,   U = (u1, u2) complex unbalance [kg m] of disks 1, 2,  e ~ CN(0, S)

and U is the generalised least-squares estimate over the speeds the condition has,

    U = (sum H^H S^-1 H)^-1 sum H^H S^-1 r,   cov U = (sum H^H S^-1 H)^-1,

S the covariance of the residuals r - H U of the labelled (training) conditions at that speed
(the probes' errors are strongly correlated: a common mounting-to-mounting shift). The methods
differ only in H:

* ``nominal``: the nominal rig model's influence at the condition's speed (model_bode.influence
  at the probe planes), in the stated measurement frame: probe x = model x, y = model y, hole 0
  at the keyphasor, the study's phase sense (r linear in U);
* ``extended``: the model with the stiffness, damping and extension of the Bode diagnosis (or,
  without a run-up, the stiffness and damping calibrated on the training conditions), and the
  measurement frame calibrated on the training conditions: per probe a complex gain g_p and a
  direction alpha_p, r_p = g_p (cos alpha_p X + sin alpha_p Y), X, Y the model's 1X at the
  probe's plane (8 numbers for 4 probes plus one phase-sense choice, against 32 for empirical);
* ``empirical``: H per dwell speed fitted to the training conditions by least squares (the
  classic influence-coefficient method; needs every speed of a predicted condition in training).
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from service.balance.data import GMM, Condition
from service.diagnosis.bode.model_bode import (
    LINEAR_EXTENSIONS,
    ModelParams,
    influence,
    model_for,
)
from service.diagnosis.bode.threads import single_blas_thread
from service.physics import load_rig

__all__ = ["METHODS", "Influence", "estimate", "fit_influence", "planes_of"]

METHODS = ("nominal", "extended", "empirical")


@dataclass
class Influence:
    method: str
    H_of: object  # callable (speed_id, rpm) -> (4, 2) complex [m / (kg m)]
    S: dict = field(default_factory=dict)  # speed_id -> (4, 4) residual covariance [m^2]
    info: dict = field(default_factory=dict)

    def H(self, speed_id: str, rpm: float) -> np.ndarray:
        return self.H_of(speed_id, rpm)


def planes_of(rig) -> list[int]:
    """Probe-plane nodes from the rig file's ``[measurement] planes`` (default: the probe node)."""
    r = load_rig(rig)
    if r.source and Path(r.source).is_file():
        d = tomllib.loads(Path(r.source).read_text())
        planes = d.get("measurement", {}).get("planes")
        if planes:
            return [int(v) for v in planes]
    return [r.probe_node]


def _pairs(train: list[Condition]):
    """(speed_id, rpm, r, U) of every labelled condition and speed."""
    return [(sid, s["rpm"], s["r"], c.U) for c in train if c.labelled for sid, s in c.speeds.items()]


def _residual_cov(inf_H, pairs) -> dict:
    S = {}
    for sid in sorted({p[0] for p in pairs}):
        E = np.array([r - inf_H(s, rpm) @ U for s, rpm, r, U in pairs if s == sid])
        if len(E) < 2:
            raise ValueError(f"speed {sid}: need >= 2 labelled conditions for the noise covariance")
        C = E.T @ E.conj() / len(E)
        S[sid] = C + 1e-6 * np.trace(C).real / C.shape[0] * np.eye(C.shape[0])
    return S


def _model_H(rig, p: ModelParams, planes, disks, rpms=()):
    """XY(rpm) -> (2 planes x (x, y), disks) model 1X; the speeds in ``rpms`` computed in one batch."""
    lm = model_for(rig, p)
    cache: dict = {}

    def fill(speeds):
        speeds = sorted({round(float(v), 3) for v in speeds} - set(cache))
        if speeds:
            for v, h in zip(speeds, influence(lm, speeds, planes, disks)):
                cache[v] = h

    fill(rpms)

    def XY(rpm: float) -> np.ndarray:
        key = round(float(rpm), 3)
        if key not in cache:
            fill([key])
        return cache[key]
    return XY


def _empirical(train):
    pairs = _pairs(train)
    H = {}
    for sid in sorted({p[0] for p in pairs}):
        R = np.array([r for s, _, r, _ in pairs if s == sid])
        U = np.array([u for s, _, _, u in pairs if s == sid])
        if len(R) < 3:
            raise ValueError(f"speed {sid}: need >= 3 labelled conditions for empirical coefficients")
        H[sid] = np.linalg.lstsq(U, R, rcond=None)[0].T

    def H_of(sid, rpm):
        if sid not in H:
            raise ValueError(f"empirical: no labelled condition at speed {sid!r} (have {', '.join(H)})")
        return H[sid]
    return H_of, {"speeds": sorted(H)}


def _frame_fit(XY, pairs, n_alpha: int = 72):
    """Per probe: direction alpha_p and complex gain g_p minimising sum |r_p - g_p m_p(alpha) U|^2;
    the phase sense (r linear in U, or in conj U via conj model) chosen by the total residual."""
    best = None
    for conj in (False, True):
        total, frame = 0.0, []
        for p in range(4):
            plane = p // 2
            rows = []
            for _, rpm, r, U in pairs:
                h = XY(rpm)
                hx, hy = h[2 * plane], h[2 * plane + 1]
                if conj:
                    hx, hy = hx.conj(), hy.conj()
                rows.append((hx @ U, hy @ U, r[p]))
            ax = np.array([a for a, _, _ in rows])
            ay = np.array([b for _, b, _ in rows])
            y = np.array([c for _, _, c in rows])
            al = np.linspace(0, math.pi, n_alpha, endpoint=False)
            m = np.cos(al)[:, None] * ax[None] + np.sin(al)[:, None] * ay[None]  # (n_alpha, n)
            mm = np.maximum(np.sum(np.abs(m) ** 2, axis=1), 1e-300)
            my = m.conj() @ y
            res = np.sum(np.abs(y) ** 2) - np.abs(my) ** 2 / mm  # residual after the best gain g = my / mm
            i = int(np.argmin(res))
            fb = (float(res[i]), float(al[i]), complex(my[i] / mm[i]))
            total += fb[0]
            frame.append((fb[1], fb[2]))
        if best is None or total < best[0]:
            best = (total, conj, frame)
    return best


def _framed(XY, conj, frame):
    def H_of(sid, rpm):
        h = XY(rpm)
        out = np.empty((4, h.shape[1]), complex)
        for p, (al, g) in enumerate(frame):
            hx, hy = h[2 * (p // 2)], h[2 * (p // 2) + 1]
            if conj:
                hx, hy = hx.conj(), hy.conj()
            out[p] = g * (math.cos(al) * hx + math.sin(al) * hy)
        return out
    return H_of


@single_blas_thread
def fit_influence(method: str, train: list[Condition], rig="rk4", *, bode: dict | None = None) -> Influence:
    """Influence coefficients of ``method`` (see module docstring) from the labelled ``train``
    conditions (and, for ``extended``, the Bode diagnosis dict of ``diagnose_bode``)."""
    if method not in METHODS:
        raise ValueError(f"method {method!r}: one of {', '.join(METHODS)}")
    pairs = _pairs(train)
    if len(pairs) < 4:
        raise ValueError(f"only {len(pairs)} labelled condition-speeds in the training set")
    r = load_rig(rig)
    planes = planes_of(r)
    if len(planes) != 2:
        raise ValueError(f"rig {r.name}: need two probe planes ([measurement] planes), have {planes}")
    disks = [d.node for d in r.disks]
    if len(disks) != 2:
        raise ValueError(f"rig {r.name}: two-plane balancing needs two disks, has {len(disks)}")
    info: dict = {"planes": planes, "disks": disks}
    if method == "empirical":
        H_of, extra = _empirical(train)
        info.update(extra)
    elif method == "nominal":
        XY = _model_H(r, ModelParams(), planes, disks)
        H_of = _framed(XY, False, [(0.0, 1.0), (math.pi / 2, 1.0), (0.0, 1.0), (math.pi / 2, 1.0)])
        info["frame"] = "stated: probe x = model x, y = model y, hole 0 at the keyphasor"
    else:
        if bode is not None:
            c = bode["calibration"]
            p = ModelParams(float(c["stiffness_scale"]), float(c["zeta"]))
            cand = next((x for x in bode["candidates"] if x["cause"] == bode.get("cause")), None)
            if cand is not None:  # a named cause: its refitted stiffness and damping (and extension)
                cp = cand["parameters"]
                p = ModelParams(float(cp["stiffness_scale"]), float(cp["zeta"]))
                if bode["cause"] in LINEAR_EXTENSIONS:
                    p = p.with_ext(bode["cause"], **cp["parameters"])
            grid = [p]
            info["physics_from"] = "bode diagnosis"
        else:
            grid = [ModelParams(s, z) for s in np.exp(np.linspace(math.log(0.8), math.log(1.8), 21)) for z in (0.01, 0.02, 0.04)]
            info["physics_from"] = "training conditions (stiffness x damping grid)"
        best = None
        for p in grid:
            XY = _model_H(r, p, planes, disks, [q[1] for q in pairs])
            res, conj, frame = _frame_fit(XY, pairs)
            if best is None or res < best[0]:
                best = (res, p, XY, conj, frame)
        _, p, XY, conj, frame = best
        H_of = _framed(XY, conj, frame)
        info.update({"model": p.to_dict(), "phase_sense_conjugated": conj,
                     "frame": [{"probe": i, "alpha_deg": math.degrees(a), "gain_abs": abs(g),
                                "gain_deg": math.degrees(np.angle(g))}
                               for i, (a, g) in enumerate(frame)]})
    inf = Influence(method, H_of, info=info)
    inf.S = _residual_cov(H_of, pairs)
    return inf


@single_blas_thread
def estimate(inf: Influence, conditions: list[Condition]) -> list[dict]:
    """GLS unbalance per condition (module docstring): g mm and angle per disk with sd."""
    out = []
    for c in conditions:
        A = np.zeros((2, 2), complex)
        b = np.zeros(2, complex)
        used = []
        for sid, s in c.speeds.items():
            if sid not in inf.S:
                continue
            H = inf.H(sid, s["rpm"])
            Wi = np.linalg.inv(inf.S[sid])
            A += H.conj().T @ Wi @ H
            b += H.conj().T @ Wi @ s["r"]
            used.append(sid)
        if not used:
            raise ValueError(f"condition {c.condition_id}: none of its speeds ({', '.join(c.speeds)}) "
                             f"has training data ({', '.join(inf.S)})")
        cov = np.linalg.inv(A)
        U = cov @ b
        d = {"condition_id": c.condition_id, "speeds": used, "U": U, "cov": cov}
        for k in range(2):
            mag = abs(U[k]) / GMM
            sd = math.sqrt(max(cov[k, k].real, 0.0) / 2) / GMM  # per real component of a circular error
            d[f"disk{k + 1}_gmm"] = mag
            d[f"disk{k + 1}_angle_deg"] = math.degrees(np.angle(U[k]))
            d.setdefault("sd", {})[f"disk{k + 1}_gmm"] = sd
            d["sd"][f"disk{k + 1}_angle_deg"] = math.degrees(min(sd / mag, math.pi)) if mag > 0 else 180.0
        out.append(d)
    return out
