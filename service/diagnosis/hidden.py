"""Hidden-effect generator for the tests and the benchmark (never called by the diagnosis).

``draw_case(seed, cause=None)`` draws a cause (or ``none``) at random, a random magnitude, a random
departure of the ordinary parameters from the rig's nominal values (stiffness, damping, unbalance
magnitude and phase: what calibration must absorb), and nuisances the diagnosis model does not
have: probe runout at 1X and 2X, sensor noise level, force noise level, a speed profile that is
not the nominal linear ramp (top speed, duration, curvature, slow speed wobble) and a keyphasor
mark at a random shaft angle. ``measure(case)`` simulates it and returns ONLY ``t, x, y, key``;
the truth stays in the :class:`Case`.

Ranges (documented in docs/diagnosis.md): anisotropy |a| 0.025-0.1 (kx/ky 1.05-1.22), looseness
stiffness loss 0.3-0.6 with the joint closed at rest and opening within the orbit (gap 0-0.5 A),
preload stiffening 4-20 % with a hardening length 3-7 A, rub clearance 0.3-0.7 A with contact
stiffness 1-5 Ky, oil-whirl onset at 50-80 % of top speed, misalignment static 2X deflection
3-10 % of A (amplified ~1/(2 zeta) at half the critical speed).

Magnitudes are drawn relative to A, the orbit scale of the fault-free run (99th percentile of
|x|, |y|: unbalance response and noise-driven motion together), so a case is always large enough
to show (a looseness gap or rub clearance far beyond the orbit is no fault at all).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.diagnosis.reduced import FAULTS, Reduced, simulate

__all__ = ["Case", "draw_case", "measure", "speed_profile"]


@dataclass(frozen=True)
class Case:
    seed: int
    cause: str
    model: Reduced
    magnitude: dict
    fs: float
    duration: float
    rpm_max: float
    curvature: float
    wobble: float


def speed_profile(t: np.ndarray, rpm_max: float, duration: float, curvature: float = 0.0,
                  wobble: float = 0.0, wobble_hz: float = 0.05) -> np.ndarray:
    """Startup speed [rad/s]: W = W_max (tau + c sin(pi tau)) (1 + w sin(2 pi f_w t)), tau = t / T."""
    tau = np.clip(t / duration, 0.0, 1.0)
    return rpm_max * 2 * np.pi / 60 * (tau + curvature * np.sin(np.pi * tau)) * (1 + wobble * np.sin(2 * np.pi * wobble_hz * t))


def draw_case(seed: int, cause: str | None = None, rig="seed-a", duration: float = 140.0,
              fs: float = 512.0, exact_duration: bool = False, second_mode: bool = True) -> Case:
    """A random case (see module docstring); ``cause`` fixes the cause, else it is drawn too.

    The run lasts ``duration`` x U(0.93, 1.07) s, or exactly ``duration`` with ``exact_duration``.
    ``second_mode``: the rotor also has the rig's second bending pair (``nominal_reduced``; the
    default, as in the diagnosis; False: the one-mode rotor of the runs logged before 24 Dec 2026).
    """
    from service.diagnosis.model import nominal_reduced

    rng = np.random.default_rng(seed)
    if cause is None:
        cause = str(rng.choice(FAULTS))
    if cause not in FAULTS:
        raise ValueError(f"unknown cause {cause!r}; one of {FAULTS}")
    nom = nominal_reduced(rig, second_mode)
    ecc = nom.ecc * rng.uniform(0.6, 1.6) * np.exp(1j * rng.uniform(0, 2 * np.pi))
    zeta = nom.zeta * rng.uniform(0.7, 1.4)
    f0 = nom.f0 * np.sqrt(rng.uniform(0.9, 1.1))
    m = nom.with_(f0=f0, zeta=zeta, ecc=ecc, force_noise=nom.force_noise * rng.uniform(0.7, 1.4),
                  sensor_noise=0.0)
    rpm_max = 7000.0 * rng.uniform(0.95, 1.05)
    dur = duration * rng.uniform(0.93, 1.07)
    if exact_duration:
        dur = float(duration)
    curv, wob = float(rng.uniform(-0.08, 0.08)), float(rng.uniform(0, 0.01))
    A = orbit_scale(m, fs, dur, rpm_max, curv, wob, seed)
    m = m.with_(sensor_noise=A * rng.uniform(0.002, 0.01))

    def ph():
        return np.exp(1j * rng.uniform(0, 2 * np.pi))

    m = m.with_(runout1=(A * rng.uniform(0.01, 0.08) * ph(), A * rng.uniform(0.01, 0.08) * ph()),
                runout2=(A * rng.uniform(0.005, 0.03) * ph(), A * rng.uniform(0.005, 0.03) * ph()))
    mag: dict = {"A_um": A * 1e6}
    if cause == "support_anisotropy":
        a = rng.uniform(0.025, 0.1) * rng.choice([-1, 1])
        m = m.with_(aniso=a)
        mag.update(a=a, ratio=(1 + a) / (1 - a))
    elif cause == "looseness":
        s, g = rng.uniform(0.3, 0.6), rng.uniform(0.0, 0.5) * A
        m = m.with_(loose_s=s, loose_gap=g)
        mag.update(s=s, gap_over_A=g / A)
    elif cause == "preload":
        p, ln = rng.uniform(0.04, 0.2), A * rng.uniform(3, 7)
        m = m.with_(preload_p=p, l_nl=ln)
        mag.update(p=p, l_over_A=ln / A)
    elif cause == "rub":
        d, k, mu = rng.uniform(0.3, 0.7) * A, rng.uniform(1, 5), rng.uniform(0.1, 0.3)
        m = m.with_(rub_delta=d, rub_kappa=k, rub_mu=mu)
        mag.update(delta_over_A=d / A, kappa=k, mu=mu)
    elif cause == "oil_whirl":
        r = rng.uniform(0.5, 0.8)
        m = m.with_(whirl_onset=r * rpm_max * 2 * np.pi / 60, whirl_rlim=A * rng.uniform(2, 6))
        mag.update(onset_over_top_speed=r)
    elif cause == "misalignment":
        a2 = A * m.w0**2 * rng.uniform(0.03, 0.1) * ph()
        m = m.with_(mis=a2)
        mag.update(static_2x_over_A=abs(a2) / m.w0**2 / A)
    return Case(seed=seed, cause=cause, model=m, magnitude=mag, fs=fs, duration=dur, rpm_max=rpm_max,
                curvature=curv, wobble=wob)


def orbit_scale(model: Reduced, fs, duration, rpm_max, curvature, wobble, seed) -> float:
    """A [m]: the 99th percentile of |x|, |y| of the fault-free run (see ``candidates.orbit_scale``)."""
    from service.diagnosis.candidates import orbit_scale as _scale

    t = np.arange(int(round(duration * fs))) / fs
    omega = speed_profile(t, rpm_max, duration, curvature, wobble)
    phi = np.concatenate(([0.0], np.cumsum(0.5 * (omega[1:] + omega[:-1])) / fs))
    x, y = simulate(model, phi, omega, fs, seed=seed + 1)
    return _scale(x, y)


def measure(case: Case) -> dict[str, np.ndarray]:
    """Simulate the case: ``{"t", "x", "y", "key"}`` only (what a probe pair and a keyphasor give)."""
    rng = np.random.default_rng(case.seed + 7919)
    fs = case.fs
    t = np.arange(int(round(case.duration * fs))) / fs
    omega = speed_profile(t, case.rpm_max, case.duration, case.curvature, case.wobble)
    phi0 = rng.uniform(0, 2 * np.pi)  # keyphasor mark at an arbitrary shaft angle
    phi = phi0 + np.concatenate(([0.0], np.cumsum(0.5 * (omega[1:] + omega[:-1])) / fs))
    x, y = simulate(case.model, phi, omega, fs, seed=case.seed + 104729)
    turns = np.floor((phi - phi0) / (2 * np.pi))
    key = np.concatenate(([0.0], (np.diff(turns) > 0).astype(float)))
    # a pulse lasts a few samples at low speed, as a real keyphasor's notch does
    key = np.maximum(key, np.concatenate(([0.0], key[:-1])))
    return {"t": t, "x": x, "y": y, "key": key}
