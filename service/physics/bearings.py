"""Support and contact force laws, written for the numba integrator and callable from Python.

All functions return the force ON THE ROTOR (Fx, Fy) [N] at a journal displaced (x, y) [m] with velocity
(vx, vy) [m/s] and spin Omega [rad/s] (> 0 from x towards y). Element kinds and their parameter vectors:

SHORT (Ocvirk, full 2-pi film; seed eq. 10), p = (mu [Pa s], R [m], L [m], c [m]):
    Fx = -mu pi R L^3 [ (Omega y + 2 vx) / (2 (c^2 - r^2)^(3/2)) + 3 x (x vx + y vy) / (c^2 - r^2)^(5/2) ]
    Fy = -mu pi R L^3 [ (2 vy - Omega x) / (2 (c^2 - r^2)^(3/2)) + 3 y (x vx + y vy) / (c^2 - r^2)^(5/2) ]
    (the seed prints a factor 2 under the squeeze term; the Reynolds quadrature in tests/physics has none)
LONG (Sommerfeld, full 2-pi film solution of seed eq. 11-12; eq. 13-14 give the polar form),
p = (mu, R, L, c); eps = r / c, radial unit e, tangential unit t (90 deg ahead), alpha' the whirl rate:
    F_r = -12 pi mu R^3 L / c^2 * eps' / (1 - eps^2)^(3/2)
    F_t = +12 pi mu R^3 L / c^2 * eps (Omega - 2 alpha') / ((2 + eps^2) (1 - eps^2)^(1/2))
HEURISTIC (Muszynska; seed eq. 6-7), p = (lam, d, m_f, k0, kappa1, kappa2, c); the fluid mass m_f is added
to the mass matrix by the model builder, the rest is here with D = d + Psi2, Psi_i = kappa_i (1 - r^2/c^2)^-3:
    -F = [[D, 2 lam Omega m_f], [-2 lam Omega m_f, D]] v
         + [[k0 - lam^2 Omega^2 m_f + Psi1, lam Omega D], [-lam Omega D, k0 - lam^2 Omega^2 m_f + Psi1]] u
LOOSE (support with a gap; per axis), p = (kx, ky [N/m], k_ratio [-], gap [m], axes 1=x 2=y 3=both):
    F_x = -kx (k_ratio x + (1 - k_ratio) dz(x)); dz(u) = u (u < 0), 0 (0 <= u <= gap), u - gap (u > gap):
    the carrier is seated on one side and can lift off by ``gap`` against a soft retention; axes not loose: -kx x
RUB (rotor-stator contact), p = (k_c [N/m], mu [-], clearance [m], angle [rad], annular 0/1):
    one-sided (rub screw along n = (cos angle, sin angle)): delta = u.n - clearance;
    annular: delta = r - clearance, n = u / r. If delta > 0: F = -k_c delta (n + mu sign(Omega) t),
    t = (-n_y, n_x) (friction opposes the surface speed of the spinning shaft).

Eccentricities of the fluid films are clipped at 0.995 c so that a Newton iterate outside the clearance
returns a large finite restoring force instead of NaN.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

SHORT, LONG, HEURISTIC, LOOSE, RUB = 0, 1, 2, 3, 4
KIND_CODE = {"short": SHORT, "long": LONG, "heuristic": HEURISTIC, "loose": LOOSE, "rub": RUB}
N_PARAMS = 8
_EPS_MAX = 0.995


@nb.njit(cache=True)
def _short(p, x, y, vx, vy, om):
    mu, R, L, c = p[0], p[1], p[2], p[3]
    r2 = x * x + y * y
    rmax2 = (_EPS_MAX * c) ** 2
    if r2 > rmax2:  # clip the eccentricity, keep the direction
        s = math.sqrt(rmax2 / r2)
        x *= s
        y *= s
        r2 = rmax2
    q = c * c - r2
    a = mu * math.pi * R * L**3
    d3 = 2.0 * q**1.5
    d5 = q**2.5  # seed eq. 10 prints 2 (c^2 - r^2)^(5/2); quadrature of the Reynolds solution gives no 2
    rv = x * vx + y * vy
    fx = -a * ((om * y + 2.0 * vx) / d3 + 3.0 * x * rv / d5)
    fy = -a * ((2.0 * vy - om * x) / d3 + 3.0 * y * rv / d5)
    return fx, fy


@nb.njit(cache=True)
def _long(p, x, y, vx, vy, om):
    mu, R, L, c = p[0], p[1], p[2], p[3]
    r = math.sqrt(x * x + y * y)
    eps = r / c
    if eps > _EPS_MAX:
        x *= _EPS_MAX / eps
        y *= _EPS_MAX / eps
        r = _EPS_MAX * c
        eps = _EPS_MAX
    a = 12.0 * math.pi * mu * R**3 * L / (c * c)
    g1 = (1.0 - eps * eps) ** -1.5
    g2 = 1.0 / ((2.0 + eps * eps) * math.sqrt(1.0 - eps * eps))
    if r > 1e-12 * c:
        ex, ey = x / r, y / r
        vr = vx * ex + vy * ey
        vt = -vx * ey + vy * ex
    else:  # at the centre g1 = 2 g2 = 1: the damping is isotropic, any split of v is the same
        ex, ey = 1.0, 0.0
        vr = vx
        vt = vy
    tx, ty = -ey, ex
    fr = -a * g1 * vr / c
    ft = a * g2 * (eps * om - 2.0 * vt / c)
    return fr * ex + ft * tx, fr * ey + ft * ty


@nb.njit(cache=True)
def _heuristic(p, x, y, vx, vy, om):
    lam, d, mf, k0, ka1, ka2, c = p[0], p[1], p[2], p[3], p[4], p[5], p[6]
    psi1 = 0.0
    psi2 = 0.0
    if ka1 != 0.0 or ka2 != 0.0:
        e2 = min((x * x + y * y) / (c * c), _EPS_MAX**2)
        f = (1.0 - e2) ** -3
        psi1 = ka1 * f
        psi2 = ka2 * f
    D = d + psi2
    kd = k0 - lam * lam * om * om * mf + psi1
    kc = lam * om * D
    gc = 2.0 * lam * om * mf
    fx = D * vx + gc * vy + kd * x + kc * y
    fy = -gc * vx + D * vy - kc * x + kd * y
    return -fx, -fy


@nb.njit(cache=True)
def _dz(u, gap):
    # one-sided lift-off: seated (full stiffness) for u < 0, free within 0..gap, on the stop beyond
    if u > gap:
        return u - gap
    if u < 0.0:
        return u
    return 0.0


@nb.njit(cache=True)
def _loose(p, x, y, vx, vy, om):
    kx, ky, kr, gap, axes = p[0], p[1], p[2], p[3], int(p[4])
    if axes & 1:
        fx = -kx * (kr * x + (1.0 - kr) * _dz(x, gap))
    else:
        fx = -kx * x
    if axes & 2:
        fy = -ky * (kr * y + (1.0 - kr) * _dz(y, gap))
    else:
        fy = -ky * y
    return fx, fy


@nb.njit(cache=True)
def _rub(p, x, y, vx, vy, om):
    kc, mu, cl, ang, annular = p[0], p[1], p[2], p[3], p[4]
    if annular > 0.5:
        r = math.sqrt(x * x + y * y)
        if r <= cl:
            return 0.0, 0.0
        nx, ny = x / r, y / r
        delta = r - cl
    else:
        nx, ny = math.cos(ang), math.sin(ang)
        delta = x * nx + y * ny - cl
        if delta <= 0.0:
            return 0.0, 0.0
    s = 1.0 if om >= 0.0 else -1.0
    fn = kc * delta
    return -fn * (nx - mu * s * ny), -fn * (ny + mu * s * nx)


@nb.njit(cache=True)
def element_force(kind, p, x, y, vx, vy, om):
    """Force on the rotor (Fx, Fy) [N] of one element of ``kind`` with parameters ``p``."""
    if kind == SHORT:
        return _short(p, x, y, vx, vy, om)
    if kind == LONG:
        return _long(p, x, y, vx, vy, om)
    if kind == HEURISTIC:
        return _heuristic(p, x, y, vx, vy, om)
    if kind == LOOSE:
        return _loose(p, x, y, vx, vy, om)
    return _rub(p, x, y, vx, vy, om)


def params_vector(values) -> np.ndarray:
    p = np.zeros(N_PARAMS)
    p[: len(values)] = values
    return p


def force(kind: str | int, params, x, y, vx, vy, omega) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised Python access: arrays of (Fx, Fy) [N]; ``kind`` a name ("short", ...) or code."""
    code = KIND_CODE[kind] if isinstance(kind, str) else int(kind)
    p = params_vector(params)
    b = np.broadcast_arrays(*(np.asarray(v, float) for v in (x, y, vx, vy, omega)))
    fx = np.empty(b[0].shape)
    fy = np.empty(b[0].shape)
    for i in np.ndindex(b[0].shape):
        fx[i], fy[i] = element_force(code, p, *(float(v[i]) for v in b))
    return fx, fy


def linearised(kind: str | int, params, x0=0.0, y0=0.0, omega=0.0, h=None) -> tuple[np.ndarray, np.ndarray]:
    """Stiffness K and damping C [2x2] with F ~ F0 - K du - C dv about (x0, y0, v = 0), by central
    differences of step ``h`` (default 1e-4 of the clearance for films, 1e-9 m otherwise)."""
    code = KIND_CODE[kind] if isinstance(kind, str) else int(kind)
    p = params_vector(params)
    if h is None:
        h = 1e-4 * p[3] if code in (SHORT, LONG) else (1e-4 * p[6] if code == HEURISTIC and p[6] > 0 else 1e-9)
    K = np.zeros((2, 2))
    C = np.zeros((2, 2))
    base = [x0, y0, 0.0, 0.0]
    for j in range(4):
        up, dn = list(base), list(base)
        up[j] += h
        dn[j] -= h
        fu = element_force(code, p, *up, omega)
        fd = element_force(code, p, *dn, omega)
        col = -(np.array(fu) - np.array(fd)) / (2 * h)
        if j < 2:
            K[:, j] = col
        else:
            C[:, j - 2] = col
    return K, C
