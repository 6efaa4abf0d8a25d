"""Jeffcott rotor: a disk on a massless flexible shaft in isotropic supports.

The stop-gap simulator of the walking skeleton, and the simplest closed-form reference:
    m x'' + c x' + k x = m e (Omega^2 cos(phi) + Omega' sin(phi)) + w_x(t)
    m y'' + c y' + k y = m e (Omega^2 sin(phi) - Omega' cos(phi)) + w_y(t)
with phi the shaft angle, Omega = phi' [rad/s], w white force noise that keeps the free mode
visible to an AR model. Natural frequency f_n = sqrt(k/m) / (2 pi), damping ratio zeta = c / (2 sqrt(k m)).

Integrated exactly per sample (zero-order hold on the force), so the sampled free response has its
discrete pole exactly at z = exp(s T) with s = -zeta w_n + j w_n sqrt(1 - zeta^2).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import expm


@dataclass(frozen=True)
class Jeffcott:
    mass: float = 0.8  # disk mass [kg]
    f_n: float = 44.0  # undamped natural frequency [Hz]
    zeta: float = 0.05  # damping ratio [-]
    unbalance: float = 2e-3 * 0.035 / 0.8  # eccentricity e = m_u r / m [m]
    force_noise: float = 0.5  # white force noise density, sd per sample [N]
    sensor_noise: float = 1e-7  # measurement noise sd [m]

    @property
    def stiffness(self) -> float:
        return self.mass * (2 * np.pi * self.f_n) ** 2

    @property
    def damping(self) -> float:
        return 2 * self.zeta * np.sqrt(self.stiffness * self.mass)

    def continuous_pole(self) -> complex:
        wn = 2 * np.pi * self.f_n
        return complex(-self.zeta * wn, wn * np.sqrt(1 - self.zeta**2))


def cycle_speed(t: np.ndarray, rpm_max: float = 7000.0, ramp: float = 140.0, hold: float = 20.0,
                rest: float = 10.0) -> np.ndarray:
    """Speed [rad/s] of a repeating cycle: startup 0 -> rpm_max in `ramp` s, hold, coastdown, rest."""
    period = 2 * ramp + hold + rest
    tau = np.mod(t, period)
    w_max = rpm_max * 2 * np.pi / 60
    return np.select(
        [tau < ramp, tau < ramp + hold, tau < 2 * ramp + hold],
        [w_max * tau / ramp, w_max, w_max * (1 - (tau - ramp - hold) / ramp)],
        0.0,
    )


@dataclass
class JeffcottStream:
    """Stateful sample generator: call :meth:`next` for each chunk of ``n`` samples."""

    rotor: Jeffcott
    fs: float
    speed: callable = cycle_speed  # t [s] -> Omega [rad/s]
    seed: int | None = None
    t: float = 0.0
    phi: float = 0.0
    _state: np.ndarray = field(default_factory=lambda: np.zeros(4))
    _rng: np.random.Generator = field(init=False)

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng(self.seed)
        r, T = self.rotor, 1.0 / self.fs
        m, c, k = r.mass, r.damping, r.stiffness
        # state (x, y, x', y'); exact ZOH discretisation of the isotropic 2-DOF system
        A = np.zeros((4, 4))
        A[0, 2] = A[1, 3] = 1.0
        A[2, 0] = A[3, 1] = -k / m
        A[2, 2] = A[3, 3] = -c / m
        B = np.zeros((4, 2))
        B[2, 0] = B[3, 1] = 1.0 / m
        big = np.zeros((6, 6))
        big[:4, :4] = A * T
        big[:4, 4:] = B * T
        E = expm(big)
        self._Ad, self._Bd = E[:4, :4], E[:4, 4:]

    def next(self, n: int) -> dict[str, np.ndarray]:
        """Arrays t [s], x, y [m], key (0/1 once-per-turn pulse), speed_rpm, angle [rad]."""
        r, T = self.rotor, 1.0 / self.fs
        t = self.t + T * np.arange(n)
        omega = self.speed(t)
        domega = np.gradient(omega, T) if n > 1 else np.zeros(n)
        phi = self.phi + np.concatenate(([0.0], np.cumsum(omega[:-1]) * T))
        me = r.mass * r.unbalance
        fx = me * (omega**2 * np.cos(phi) + domega * np.sin(phi)) + r.force_noise * self._rng.standard_normal(n)
        fy = me * (omega**2 * np.sin(phi) - domega * np.cos(phi)) + r.force_noise * self._rng.standard_normal(n)
        out = np.empty((n, 2))
        s = self._state
        Ad, Bd = self._Ad, self._Bd
        for i in range(n):  # 4x4 recursion; the demo runs a few thousand samples/s per machine
            out[i] = s[:2]
            s = Ad @ s + Bd @ np.array((fx[i], fy[i]))
        self._state = s
        turns = np.floor(phi / (2 * np.pi))
        prev = np.floor(self.phi / (2 * np.pi) - 1e-12) if self.t > 0 else turns[0] - 1
        key = (np.diff(np.concatenate(([prev], turns))) > 0).astype(np.float64)
        self.t = float(t[-1] + T)
        self.phi = float(phi[-1] + omega[-1] * T)
        noise = r.sensor_noise * self._rng.standard_normal((2, n))
        return {
            "t": t,
            "x": out[:, 0] + noise[0],
            "y": out[:, 1] + noise[1],
            "key": key,
            "speed_rpm": omega * 60 / (2 * np.pi),
            "angle": np.mod(phi, 2 * np.pi),
        }
