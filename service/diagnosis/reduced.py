"""Probe-equivalent reduced rotor: the first bending mode seen at the probe, plus the fault catalog.

The diagnosis fits models many times per record, so it works on the first mode of the rotor in
each direction as seen at the probe (mass-normalised, two translational DOFs), the nominal values
of which come from the FE rig (:func:`service.diagnosis.model.nominal_reduced`). Equations of motion
per unit modal mass [m/s^2], u = (x, y):

    x'' + C x' + Kx x = e (W^2 cos(phi + b) + W' sin(phi + b)) + a2 cos(2 phi + g2) + Fx_nl + w_x
    y'' + C y' + Ky y = e (W^2 sin(phi + b) - W' cos(phi + b)) + a2 sin(2 phi + g2) + Fy_nl + w_y

with Kx = w0^2 (1 + a), Ky = w0^2 (1 - a), C = 2 zeta w0, phi the shaft angle, W = phi'. The
catalog terms (each zero in the nominal model):

* support_anisotropy: a != 0 (kx/ky = (1 + a)/(1 - a)).
* misalignment: a 2X forcing a2 [m/s^2] at phase g2 (speed independent, forward).
* looseness: a vertical joint that opens above y = g: the support loses the fraction s of its
  stiffness there, Fy_nl = + s Ky (y - g) [y > g]  (a softening, one-sided piecewise spring: the
  frequency drops with amplitude and 2X/3X appear).
* preload: a static radial load y0 on a hardening (cubic) support k3 = Ky / l_nl^2, about the
  offset: k3 ((y0 + y)^3 - y0^3) = Ky (p y + q y^2 + y^3 / l_nl^2), p = 3 y0^2 / l_nl^2,
  q = sqrt(3 p) / l_nl: a stiffer vertical direction and a 2X in y that grows with the square of
  the 1X amplitude.
* rub: one-sided contact at the top beyond y = delta with stiffness kc = kappa Ky and Coulomb
  friction mu: Fy_nl = - kc (y - delta) [y > delta], Fx_nl = + mu kc (y - delta) [y > delta] sign W.
* oil_whirl: the fluid's tangential force k_t (-y, x), k_t = C w0 (W / W_th) / (1 + r^2 / r_lim^2)
  (Muszynska's lambda W D cross-coupling; forward-whirl damping C w0 (1 - W/W_th) vanishes at the
  onset speed W_th, the saturation caps the whirl orbit near r_lim).

Second mode (off unless ``f2`` is finite; #14): the next bending pair, above the run's top speed,
adds its forced 1X at the probe analytically, quasi-static in speed (its resonance is never crossed
and its noise response lies above the bands), driven by the same unbalance:

    x2 = Re(e2 g2x e^{j phi}),  y2 = Re(-j e2 g2y e^{j phi}),  g2d = W^2 / (K2d - W^2 + 2 j zeta2 sqrt(K2d) W)

with e2 = ``mode2`` x e (so calibrating the unbalance scales both modes), K2x = w2^2 (1 + a)^r,
K2y = w2^2 ((1 - a) (1 + p))^r: a support stiffness change reaches the second pair r times as
strongly as the first in ln(stiffness) (r = ``split2``, from the FE rig; ~1 + r a for small a), for
the linear catalog terms (anisotropy a, preload stiffening p); the one-sided ones (looseness, rub)
leave it alone.

Integrated by classic RK4 with ``substeps`` steps per output sample; the shaft angle within a
sample advances at the sample's speed. Force noise w is white, held per output sample.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numba
import numpy as np

__all__ = ["Reduced", "simulate", "second_mode_1x", "FAULTS"]

FAULTS = ("none", "support_anisotropy", "looseness", "preload", "rub", "oil_whirl", "misalignment")


@dataclass(frozen=True)
class Reduced:
    """Parameters of the probe-equivalent model (SI; per unit modal mass)."""

    f0: float = 44.0            # undamped natural frequency, mean of x and y [Hz]
    zeta: float = 0.05          # damping ratio [-]
    ecc: complex = 8.75e-5      # unbalance response scale e exp(j b) [m]
    force_noise: float = 0.6    # sd of the white acceleration noise per sample [m/s^2]
    sensor_noise: float = 1e-7  # probe noise sd [m]
    # catalog parameters (nominal: all zero)
    aniso: float = 0.0          # a [-]
    mis: complex = 0.0          # a2 exp(j g2) [m/s^2]
    loose_s: float = 0.0        # s [-]
    loose_gap: float = 0.0      # g [m]
    preload_p: float = 0.0      # p [-]
    l_nl: float = 3e-3          # hardening length of the preloaded support [m]
    rub_kappa: float = 0.0      # kc / Ky [-]
    rub_delta: float = 0.0      # contact clearance [m]
    rub_mu: float = 0.2         # friction coefficient [-]
    whirl_onset: float = np.inf  # W_th [rad/s]
    whirl_rlim: float = 300e-6   # whirl orbit saturation radius [m]
    runout1: tuple = (0j, 0j)   # probe runout at 1X, (x, y) complex [m] (nuisance, generator only)
    runout2: tuple = (0j, 0j)   # probe runout at 2X
    f2: float = np.inf          # second mode's natural frequency [Hz] (inf: one-mode model)
    zeta2: float = 0.05         # its damping ratio [-]
    mode2: complex = 0j         # its unbalance response scale relative to the first mode's, e2 / e [-]
    split2: float = 1.0         # r: its sensitivity to a support stiffness change over the first mode's [-]

    def with_(self, **kw) -> Reduced:
        return replace(self, **kw)

    @property
    def has_second_mode(self) -> bool:
        return bool(np.isfinite(self.f2) and self.mode2)

    @property
    def w0(self) -> float:
        return 2 * np.pi * self.f0


@numba.njit(cache=True)
def _rhs(s, ph, W, dW, p, out):
    x, y, vx, vy = s[0], s[1], s[2], s[3]
    Kx, Ky, C, er, ei, mr, mi, ls, lg, pp, pq, rk, rd, rmu, wcoef, rl2 = (
        p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8], p[9], p[10], p[11], p[12], p[13], p[14], p[15])
    c1 = np.cos(ph)
    s1 = np.sin(ph)
    # e exp(j b) exp(j phi): real and imaginary parts
    ucos = er * c1 - ei * s1
    usin = er * s1 + ei * c1
    c2 = c1 * c1 - s1 * s1
    s2 = 2 * s1 * c1
    fx = W * W * ucos + dW * usin + (mr * c2 - mi * s2)
    fy = W * W * usin - dW * ucos + (mr * s2 + mi * c2)
    if ls > 0.0 and y > lg:
        fy += ls * Ky * (y - lg)
    if pp != 0.0:
        fy -= Ky * (pp * y + pq * y * y + y * y * y * p[16])
    if rk > 0.0 and y > rd:
        pen = rk * Ky * (y - rd)
        fy -= pen
        fx += rmu * pen * (1.0 if W >= 0 else -1.0)
    if wcoef != 0.0:
        kt = wcoef * W / (1.0 + (x * x + y * y) / rl2)
        fx -= kt * y
        fy += kt * x
    out[0] = vx
    out[1] = vy
    out[2] = fx - C * vx - Kx * x
    out[3] = fy - C * vy - Ky * y


@numba.njit(cache=True)
def _integrate(phi, W, dW, p, noise, fs, substeps):
    n = phi.size
    res = np.empty((n, 2))
    s = np.zeros(4)
    k1 = np.empty(4)
    k2 = np.empty(4)
    k3 = np.empty(4)
    k4 = np.empty(4)
    tmp = np.empty(4)
    h = 1.0 / (fs * substeps)
    for i in range(n):
        res[i, 0] = s[0]
        res[i, 1] = s[1]
        for j in range(substeps):
            ph = phi[i] + W[i] * h * j
            _rhs(s, ph, W[i], dW[i], p, k1)
            k1[2] += noise[i, 0]
            k1[3] += noise[i, 1]
            for q in range(4):
                tmp[q] = s[q] + 0.5 * h * k1[q]
            _rhs(tmp, ph + 0.5 * h * W[i], W[i], dW[i], p, k2)
            k2[2] += noise[i, 0]
            k2[3] += noise[i, 1]
            for q in range(4):
                tmp[q] = s[q] + 0.5 * h * k2[q]
            _rhs(tmp, ph + 0.5 * h * W[i], W[i], dW[i], p, k3)
            k3[2] += noise[i, 0]
            k3[3] += noise[i, 1]
            for q in range(4):
                tmp[q] = s[q] + h * k3[q]
            _rhs(tmp, ph + h * W[i], W[i], dW[i], p, k4)
            k4[2] += noise[i, 0]
            k4[3] += noise[i, 1]
            for q in range(4):
                s[q] += h / 6.0 * (k1[q] + 2 * k2[q] + 2 * k3[q] + k4[q])
            if not (abs(s[0]) < 1.0 and abs(s[1]) < 1.0):
                # diverged (an unstable candidate): freeze rather than overflow
                for q in range(4):
                    s[q] = 0.0
    return res


def _param_vector(m: Reduced) -> np.ndarray:
    w0 = m.w0
    C = 2 * m.zeta * w0
    q = np.sqrt(3 * max(m.preload_p, 0.0)) / m.l_nl * np.sign(m.preload_p) if m.preload_p else 0.0
    wcoef = C * w0 / m.whirl_onset if np.isfinite(m.whirl_onset) and m.whirl_onset > 0 else 0.0
    return np.array([
        w0**2 * (1 + m.aniso), w0**2 * (1 - m.aniso), C,
        complex(m.ecc).real, complex(m.ecc).imag, complex(m.mis).real, complex(m.mis).imag,
        m.loose_s, m.loose_gap, m.preload_p, q, m.rub_kappa, m.rub_delta, m.rub_mu,
        wcoef, m.whirl_rlim**2, 1.0 / m.l_nl**2,
    ], float)


def simulate(model: Reduced, phi: np.ndarray, omega: np.ndarray, fs: float, seed: int | None = 0,
             substeps: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Probe displacements x, y [m] for a shaft angle phi [rad] and speed omega [rad/s] per sample.

    ``seed`` fixes the force and sensor noise; the diagnosis uses one seed for every model it
    compares (common random numbers), so that differences come from the parameters only.
    """
    phi = np.ascontiguousarray(phi, float)
    omega = np.ascontiguousarray(omega, float)
    if phi.shape != omega.shape or phi.ndim != 1:
        raise ValueError("phi and omega must be 1-D arrays of the same length")
    if not (np.all(np.isfinite(phi)) and np.all(np.isfinite(omega))):
        raise ValueError("phi and omega must be finite (trim the record to the keyed part first)")
    dW = np.gradient(omega, 1.0 / fs) if omega.size > 1 else np.zeros_like(omega)
    rng = np.random.default_rng(seed)
    noise = model.force_noise * rng.standard_normal((phi.size, 2))
    xy = _integrate(phi, omega, dW, _param_vector(model), noise, float(fs), int(substeps))
    x = xy[:, 0] + model.sensor_noise * rng.standard_normal(phi.size)
    y = xy[:, 1] + model.sensor_noise * rng.standard_normal(phi.size)
    if model.has_second_mode:
        x2, y2 = second_mode_1x(model, phi, omega)
        x, y = x + x2, y + y2
    for k, ro in ((1, model.runout1), (2, model.runout2)):
        if ro[0] or ro[1]:
            e = np.exp(1j * k * phi)
            x = x + np.real(ro[0] * e)
            y = y + np.real(ro[1] * e)
    return x, y


def second_mode_1x(model: Reduced, phi: np.ndarray, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The second mode's forced 1X at the probe, x2 and y2 [m] (module docstring); zero when off."""
    if not model.has_second_mode:
        zero = np.zeros(np.shape(phi))
        return zero, zero.copy()
    w2 = 2 * np.pi * model.f2
    u = model.mode2 * complex(model.ecc) * np.exp(1j * np.asarray(phi, float))
    W = np.asarray(omega, float)
    r = model.split2
    out = []
    # the first pair's stiffness factors raised to r: r is a ratio of logarithmic sensitivities
    # (ln split2 / ln split1), and the power stays positive for any factor the catalog can reach
    for K, turn in ((w2**2 * (1 + model.aniso) ** r, 1.0),
                    (w2**2 * ((1 - model.aniso) * (1 + max(model.preload_p, 0.0))) ** r, -1j)):
        out.append(np.real(turn * u * W**2 / (K - W**2 + 2j * model.zeta2 * np.sqrt(K) * W)))
    return out[0], out[1]
