"""Fluid-film forces: the closed forms (seed eq. 10, eq. 11-14) against quadrature of the Reynolds equation."""
import numpy as np
import pytest

from service.physics.bearings import force

MU, R, L, C = 0.02, 0.0255, 0.03, 220e-6
CASES = [  # x, y [m], vx, vy [m/s], Omega [rad/s]
    (0.3 * C, 0.0, 0.0, 0.0, 500.0),
    (0.5 * C, -0.4 * C, 0.01, 0.02, 700.0),
    (-0.2 * C, 0.7 * C, -0.03, 0.005, 300.0),
    (0.05 * C, 0.02 * C, 0.0, -0.01, 0.0),
]
TH = np.linspace(0.0, 2 * np.pi, 20001)[:-1]
DTH = TH[1] - TH[0]


def _film(x, y, vx, vy, om):
    h = C - x * np.cos(TH) - y * np.sin(TH)
    s = 0.5 * om * (x * np.sin(TH) - y * np.cos(TH)) - vx * np.cos(TH) - vy * np.sin(TH)  # Omega/2 dh/dth + dh/dt
    return h, s


def _short_quadrature(x, y, vx, vy, om):
    # p = 6 mu s / h^3 (z^2 - L^2/4); F = -int int p n R dth dz, int (z^2 - L^2/4) dz = -L^3/6
    h, s = _film(x, y, vx, vy, om)
    g = MU * R * L**3 * s / h**3
    return np.sum(g * np.cos(TH)) * DTH, np.sum(g * np.sin(TH)) * DTH


def _long_quadrature(x, y, vx, vy, om):
    # (1/R^2) d/dth (h^3 / (12 mu) dp/dth) = s, periodic p
    h, s = _film(x, y, vx, vy, om)
    sint = np.concatenate(([0.0], np.cumsum(0.5 * (s[1:] + s[:-1])) * DTH))
    a = 12 * MU * R**2 * sint
    c0 = -np.sum(a / h**3) / np.sum(1 / h**3)
    dp = (a + c0) / h**3
    p = np.concatenate(([0.0], np.cumsum(0.5 * (dp[1:] + dp[:-1])) * DTH))
    return -L * R * np.sum(p * np.cos(TH)) * DTH, -L * R * np.sum(p * np.sin(TH)) * DTH


@pytest.mark.parametrize("case", CASES)
def test_short_bearing_closed_form_matches_reynolds_quadrature(case):
    fx, fy = force("short", [MU, R, L, C], *case)
    qx, qy = _short_quadrature(*case)
    scale = np.hypot(qx, qy)
    assert scale > 0
    np.testing.assert_allclose([fx, fy], [qx, qy], atol=1e-4 * scale)


@pytest.mark.parametrize("case", CASES)
def test_long_bearing_closed_form_matches_reynolds_quadrature(case):
    fx, fy = force("long", [MU, R, L, C], *case)
    qx, qy = _long_quadrature(*case)
    scale = np.hypot(qx, qy)
    assert scale > 0
    np.testing.assert_allclose([fx, fy], [qx, qy], atol=2e-3 * scale)


def test_short_bearing_static_load_capacity_textbook():
    # Ocvirk: W = mu Omega R L^3 / (4 c^2) * eps / (1 - eps^2)^2 * sqrt(pi^2 (1 - eps^2) + 16 eps^2)
    # holds for the half (pi) film; the full film of eq. 10 has only the tangential part
    # W_t = mu Omega R L^3 pi eps / (4 c^2 (1 - eps^2)^1.5) * 2 (both halves add).
    eps, om = 0.4, 600.0
    fx, fy = force("short", [MU, R, L, C], eps * C, 0.0, 0.0, 0.0, om)
    wt = 2 * MU * om * R * L**3 / (4 * C**2) * np.pi * eps / (1 - eps**2) ** 1.5
    np.testing.assert_allclose(fy, wt, rtol=1e-12)
    assert abs(fx) < 1e-12 * abs(fy)
