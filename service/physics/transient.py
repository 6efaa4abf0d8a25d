"""Transient runs along a speed profile: startup, coastdown, steady, or any Omega(t).

The reduced model (:mod:`service.physics.reduce`) in state form z = [eta; eta'],

    z' = A(Omega) z + b(t) + P g(S z, Omega),  A = [[0, I], [-Mr^-1 Kr, -Mr^-1 (Cr + Omega Gr)]]
    b  = Mr^-1 T^T [F0 + Omega^2 (cos phi U1c + sin phi U1s) + Omega' (sin phi U1c - cos phi U1s)
                    + cos 2phi W2c + sin 2phi W2s + w(t)]

is integrated with the trapezoidal rule (A-stable, 2nd order) at ``substeps`` steps per output
sample. A(Omega) is frozen per output sample (the speed changes by < 0.1 rpm in 2 ms of a run-up).
The nonlinear element forces g are implicit: each step solves the small system
w = S c + S Gam P g(w) for the element DOFs w = (x, y, x', y') by Newton's method, so the stiff
fluid-film damping needs no tiny step. w(t) is the broadband force (white per output sample,
linearly interpolated inside a sample). The keyphasor is 1 on the first sample of each shaft turn.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numba as nb
import numpy as np

from service.physics.beam import X, Y, dof
from service.physics.bearings import element_force
from service.physics.model import SystemModel, build_model
from service.physics.reduce import reduce_model

RPM = 2 * np.pi / 60  # rad/s per rpm


@dataclass(frozen=True)
class SpeedProfile:
    """Piecewise-linear speed: knots ``times`` [s] and ``rpm``; held after the last knot, or repeated
    with ``period`` [s] when given."""

    times: tuple[float, ...]
    rpm: tuple[float, ...]
    period: float | None = None

    def __post_init__(self):
        if len(self.times) != len(self.rpm) or len(self.times) < 1 or np.any(np.diff(self.times) < 0):
            raise ValueError("speed profile: need matching, non-decreasing times and rpm")

    def omega(self, t) -> np.ndarray:
        """Spin speed [rad/s] at times t [s]."""
        t = np.asarray(t, float)
        if self.period:
            t = np.mod(t, self.period)
        return np.interp(t, self.times, self.rpm) * RPM

    def __call__(self, t):
        return self.omega(t)

    @classmethod
    def named(cls, name: str, rpm_max: float = 7000.0, duration: float = 140.0) -> SpeedProfile:
        """'startup' 0 -> rpm_max linearly over ``duration``; 'coastdown' the reverse; 'steady'."""
        if not (rpm_max >= 0 and duration > 0):
            raise ValueError("rpm_max must be >= 0 and duration > 0")
        if name == "startup":
            return cls((0.0, duration), (0.0, rpm_max))
        if name == "coastdown":
            return cls((0.0, duration), (rpm_max, 0.0))
        if name == "steady":
            return cls((0.0, duration), (rpm_max, rpm_max))
        raise ValueError(f"profile {name!r}: use startup, coastdown or steady")

    @classmethod
    def cycle(cls, rpm_max: float = 7000.0, ramp: float = 140.0, hold: float = 20.0, rest: float = 10.0) -> SpeedProfile:
        """Repeating machine cycle: startup in ``ramp`` s, hold, coastdown, rest (the demo's duty)."""
        t = (0.0, ramp, ramp + hold, 2 * ramp + hold, 2 * ramp + hold + rest)
        return cls(t, (0.0, rpm_max, rpm_max, 0.0, 0.0), period=t[-1])


@dataclass
class Record:
    """A simulated run: t [s], x, y [m] at the probe, key (0/1), speed_rpm [rpm], angle [rad, 0..2pi)."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    key: np.ndarray
    speed_rpm: np.ndarray
    angle: np.ndarray
    fs: float
    rig: str = ""
    faults: tuple = ()
    extra: dict = field(default_factory=dict)  # other outputs, e.g. {"x@6": array}

    def __iter__(self):  # t, x, y, key, speed = simulate_run(...)
        return iter((self.t, self.x, self.y, self.key, self.speed_rpm))

    def __len__(self):
        return len(self.t)


@nb.njit(cache=True)
def _g_all(kinds, params, w, om, out):
    for e in range(len(kinds)):
        fx, fy = element_force(kinds[e], params[e], w[4 * e], w[4 * e + 1], w[4 * e + 2], w[4 * e + 3], om)
        out[2 * e] = fx
        out[2 * e + 1] = fy


@nb.njit(cache=True)
def _integrate(z, A0, AG, B, Cout, om, dom, ph, wn, substeps, h, om_blk, kinds, params, sel, P, out):
    """Advance z over len(out) output samples; B columns: F0, U1c, U1s, W2c, W2s, Nx, Ny (state form).
    om_blk[i]: the speed the matrices are frozen at for output sample i (block-wise constant)."""
    n = z.shape[0]
    nout = out.shape[0]
    ne = kinds.shape[0]
    nw = 4 * ne
    Id = np.eye(n)
    Phi = np.eye(n)
    Gam = np.zeros((n, n))
    GP = np.zeros((n, 2 * ne))
    Q = np.zeros((nw, 2 * ne))
    g0 = np.zeros(2 * ne)
    g1 = np.zeros(2 * ne)
    w = np.zeros(nw)
    if ne > 0:
        for k in range(nw):
            w[k] = z[sel[k]]
        _g_all(kinds, params, w, om[0], g0)
    j = 0
    cphi = math.cos(ph[0])
    sphi = math.sin(ph[0])
    # force coefficients of the B columns (F0, U1c, U1s, W2c, W2s, Nx, Ny) at the step ends
    k0 = np.zeros(7)
    k1 = np.zeros(7)
    k0[0] = 1.0
    k0[1] = om[0] ** 2 * cphi + dom[0] * sphi
    k0[2] = om[0] ** 2 * sphi - dom[0] * cphi
    k0[3] = math.cos(2 * ph[0])
    k0[4] = math.sin(2 * ph[0])
    k0[5] = wn[0, 0]
    k0[6] = wn[0, 1]
    GB = np.zeros((n, 7))
    Jm = np.zeros((nw, nw))
    z = z.copy()
    zc = np.zeros(n)
    for i in range(nout):
        for c in range(Cout.shape[0]):
            acc = 0.0
            for r in range(n):
                acc += Cout[c, r] * z[r]
            out[i, c] = acc
        if i == 0 or om_blk[i] != om_blk[i - 1]:
            omm = om_blk[i]
            A = A0 + omm * AG
            Li = np.linalg.inv(Id - 0.5 * h * A)
            Phi = np.ascontiguousarray(Li @ (Id + 0.5 * h * A))
            Gam = np.ascontiguousarray(0.5 * h * Li)
            GB = np.ascontiguousarray(Gam @ B)
            if ne > 0:
                GP = Gam @ P
                for k in range(nw):
                    Q[k, :] = GP[sel[k], :]
        for s in range(substeps):
            j = i * substeps + s + 1
            a = (s + 1) / substeps
            wx = wn[i, 0] + a * (wn[i + 1, 0] - wn[i, 0])
            wy = wn[i, 1] + a * (wn[i + 1, 1] - wn[i, 1])
            cphi = math.cos(ph[j])
            sphi = math.sin(ph[j])
            c2 = math.cos(2 * ph[j])
            s2 = math.sin(2 * ph[j])
            o2 = om[j] ** 2
            k1[0] = 1.0
            k1[1] = o2 * cphi + dom[j] * sphi
            k1[2] = o2 * sphi - dom[j] * cphi
            k1[3] = c2
            k1[4] = s2
            k1[5] = wx
            k1[6] = wy
            for r in range(n):  # zc = Phi z + Gam B (k0 + k1), without temporaries
                acc = 0.0
                for c in range(n):
                    acc += Phi[r, c] * z[c]
                for c in range(7):
                    acc += GB[r, c] * (k0[c] + k1[c])
                zc[r] = acc
            if ne > 0:
                for r in range(n):
                    for c in range(2 * ne):
                        zc[r] += GP[r, c] * g0[c]
                # Newton on the element DOFs: w = S zc + Q g(w)
                for k in range(nw):
                    w[k] = zc[sel[k]] + 0.0
                wc = w.copy()
                for _ in range(30):
                    _g_all(kinds, params, w, om[j], g1)
                    res = w - wc - Q @ g1
                    # Jacobian by forward differences, element by element (block diagonal dg/dw)
                    for k in range(nw):
                        for m in range(nw):
                            Jm[k, m] = 1.0 if k == m else 0.0
                    for e in range(ne):
                        for m in range(4):
                            col = 4 * e + m
                            dw = 1e-7 * (abs(w[col]) + 1e-6)
                            w[col] += dw
                            fx, fy = element_force(kinds[e], params[e], w[4 * e], w[4 * e + 1], w[4 * e + 2], w[4 * e + 3], om[j])
                            w[col] -= dw
                            dgx = (fx - g1[2 * e]) / dw
                            dgy = (fy - g1[2 * e + 1]) / dw
                            for k in range(nw):
                                Jm[k, col] -= Q[k, 2 * e] * dgx + Q[k, 2 * e + 1] * dgy
                    dlt = np.linalg.solve(Jm, res)
                    w -= dlt
                    nrm = 0.0
                    ref = 1e-12
                    for k in range(nw):
                        nrm = max(nrm, abs(dlt[k]))
                        ref = max(ref, abs(w[k]))
                    if nrm <= 1e-10 * ref:
                        break
                _g_all(kinds, params, w, om[j], g1)
                for r in range(n):
                    for c in range(2 * ne):
                        zc[r] += GP[r, c] * g1[c]
                g0[:] = g1
            z, zc = zc, z
            k0[:] = k1
    return z


def _keyphasor(phi: np.ndarray, phi_prev: float | None) -> np.ndarray:
    turns = np.floor(phi / (2 * np.pi))
    prev = np.floor(phi_prev / (2 * np.pi)) if phi_prev is not None else turns[0] - 1
    return (np.diff(np.concatenate(([prev], turns))) > 0).astype(np.float64)


class RotorStream:
    """Stateful simulator of ``rig`` along ``speed`` (a :class:`SpeedProfile` or callable t -> Omega [rad/s]).

    ``next(n)`` returns the next ``n`` output samples as a dict t, x, y [m], key, speed_rpm, angle
    (the same protocol as the skeleton's Jeffcott stream). ``force_noise`` [N, sd per axis and sample]
    defaults to the rig's; ``sensor_noise`` [m] is white measurement noise.
    """

    def __init__(self, rig="seed-a", speed: Callable | SpeedProfile | None = None, fs: float = 512.0, *, faults=(),
                 seed: int | None = None,
                 force_noise: float | None = None, sensor_noise: float = 0.0, substeps: int = 8, n_modes: int = 12,
                 refresh: int = 8,
                 outputs: tuple[tuple[int, str], ...] = ()):
        if not (np.isfinite(fs) and fs > 0):
            raise ValueError(f"fs must be a positive number of Hz, not {fs!r}")
        if substeps < 1 or refresh < 1:
            raise ValueError("substeps and refresh must be >= 1")
        model = rig if isinstance(rig, SystemModel) else build_model(rig, faults)
        self.model = model
        self.fs = float(fs)
        self.speed = speed if speed is not None else SpeedProfile.cycle()
        self.substeps = int(substeps)
        self.refresh = int(refresh)
        self.h = 1.0 / (self.fs * self.substeps)
        self.force_noise = model.rig.force_noise if force_noise is None else float(force_noise)
        self.sensor_noise = float(sensor_noise)
        self.rng = np.random.default_rng(seed)
        red = reduce_model(model, n_modes)
        self.reduced = red
        T = red.T
        r = T.shape[1]
        Minv = np.linalg.inv(red.M)
        n = 2 * r
        A0 = np.zeros((n, n))
        A0[:r, r:] = np.eye(r)
        A0[r:, :r] = -Minv @ red.K
        A0[r:, r:] = -Minv @ red.C
        AG = np.zeros((n, n))
        AG[r:, r:] = -Minv @ red.G
        e = np.zeros((model.n, 2))
        e[dof(model.noise_node, X), 0] = 1.0
        e[dof(model.noise_node, Y), 1] = 1.0
        Fcols = np.column_stack([model.F0, model.U1c, model.U1s, model.W2c, model.W2s, e])
        B = np.zeros((n, Fcols.shape[1]))
        B[r:] = Minv @ T.T @ Fcols
        outs = [(model.probe_node, "x"), (model.probe_node, "y")] + list(outputs)
        Cout = np.zeros((len(outs), n))
        for k, (nd, ax) in enumerate(outs):
            Cout[k, :r] = T[dof(nd, {"x": X, "y": Y}[ax])]
        self._outs = outs
        ne = len(model.nonlinear)
        kinds = np.array([el.kind for el in model.nonlinear], dtype=np.int64)
        params = np.array([el.params for el in model.nonlinear]).reshape(ne, -1) if ne else np.zeros((0, 8))
        sel = np.zeros(4 * ne, dtype=np.int64)
        P = np.zeros((n, 2 * ne))
        bidx = {int(d): k for k, d in enumerate(red.boundary)}
        for k, el in enumerate(model.nonlinear):
            ix, iy = bidx[dof(el.node, X)], bidx[dof(el.node, Y)]
            sel[4 * k: 4 * k + 4] = (ix, iy, r + ix, r + iy)
            P[r:, 2 * k] = Minv[:, ix]
            P[r:, 2 * k + 1] = Minv[:, iy]
        self._arrays = (A0, AG, B, Cout)
        self._nl = (kinds, params, sel, P)
        self.z = np.zeros(n)
        self.t = 0.0
        self.phi = 0.0
        self._phi_prev: float | None = None
        self._wn = self.force_noise * self.rng.standard_normal(2)

    def _speed(self, t: np.ndarray) -> np.ndarray:
        return np.asarray(self.speed(t), float) * np.ones_like(t)

    def next(self, n: int) -> dict[str, np.ndarray]:
        n = int(n)
        if n <= 0:
            raise ValueError("n must be positive")
        k = self.substeps
        tt = self.t + self.h * np.arange(n * k + 1)
        om = self._speed(tt)
        ph = self.phi + np.concatenate(([0.0], np.cumsum(0.5 * (om[1:] + om[:-1]) * self.h)))
        dom = np.gradient(om, self.h) if len(om) > 1 else np.zeros_like(om)
        wn = np.empty((n + 1, 2))
        wn[0] = self._wn
        wn[1:] = self.force_noise * self.rng.standard_normal((n, 2))
        A0, AG, B, Cout = self._arrays
        kinds, params, sel, P = self._nl
        out = np.zeros((n, Cout.shape[0]))
        # matrices frozen per block of ``refresh`` samples, at the block's middle, counted from the
        # start of the run so that the result does not depend on how the run is chunked
        first = int(round(self.t * self.fs))
        blk = (first + np.arange(n)) // self.refresh
        om_blk = self._speed((blk * self.refresh + 0.5 * self.refresh) / self.fs)
        self.z = _integrate(self.z, A0, AG, B, Cout, om, dom, ph, wn, k, self.h, om_blk, kinds, params, sel, P, out)
        idx = np.arange(n) * k
        phi_s = ph[idx]
        key = _keyphasor(phi_s, self._phi_prev)
        self._phi_prev = float(phi_s[-1])
        self.t = float(tt[-1])
        self.phi = float(ph[-1])
        self._wn = wn[-1].copy()
        res = {
            "t": tt[idx],
            "x": out[:, 0] + (self.sensor_noise * self.rng.standard_normal(n) if self.sensor_noise else 0.0),
            "y": out[:, 1] + (self.sensor_noise * self.rng.standard_normal(n) if self.sensor_noise else 0.0),
            "key": key,
            "speed_rpm": om[idx] / RPM,
            "angle": np.mod(phi_s, 2 * np.pi),
        }
        for c, (nd, ax) in enumerate(self._outs[2:], start=2):
            res[f"{ax}@{nd}"] = out[:, c]
        return res

    def chunks(self, total: int, chunk: int = 512) -> Iterator[dict[str, np.ndarray]]:
        done = 0
        while done < total:
            m = min(chunk, total - done)
            yield self.next(m)
            done += m


def simulate_run(rig="seed-a", profile: str | SpeedProfile | Callable = "startup", *, rpm_max: float = 7000.0,
                 duration: float = 140.0, fs: float = 512.0,
                 faults=(), noise: float = 0.0, seed: int | None = None, force_noise: float | None = None, substeps: int = 8,
                 n_modes: int = 12,
                 refresh: int = 8, outputs: tuple[tuple[int, str], ...] = ()) -> Record:
    """Simulate one run; returns a :class:`Record` (unpacks as ``t, x, y, key, speed_rpm``).

    rig: shipped name, TOML path, :class:`Rig` or built :class:`SystemModel`. profile: 'startup'
    (0 -> rpm_max over duration), 'coastdown', 'steady', a SpeedProfile or callable t -> Omega [rad/s].
    noise: white measurement noise, sd relative to each channel's RMS over the run. force_noise: broadband
    force [N] at the rig's excitation node (None: the rig's value). outputs: extra (node, 'x'|'y') channels
    returned in ``Record.extra``.
    """
    if not (duration > 0):
        raise ValueError(f"duration must be positive, got {duration!r}")
    speed = SpeedProfile.named(profile, rpm_max, duration) if isinstance(profile, str) else profile
    rng = np.random.default_rng(seed)
    stream = RotorStream(rig, speed, fs, faults=faults, seed=None if seed is None else int(rng.integers(2**63)),
                         force_noise=force_noise, substeps=substeps, n_modes=n_modes, refresh=refresh, outputs=outputs)
    n = int(round(duration * fs))
    d = stream.next(n)
    x, y = d["x"], d["y"]
    if noise:
        x = x + noise * np.sqrt(np.mean(x**2)) * rng.standard_normal(n)
        y = y + noise * np.sqrt(np.mean(y**2)) * rng.standard_normal(n)
    extra = {k: v for k, v in d.items() if "@" in k}
    model = stream.model
    return Record(d["t"], x, y, d["key"], d["speed_rpm"], d["angle"], float(fs), model.rig.name, model.faults, extra)
