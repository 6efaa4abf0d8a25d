"""Synthetic records with known answers for the identification tests."""
from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

from service.ident.poles import fzeta_to_z


def ar2_coefficients(f_hz: float, zeta: float, fs: float) -> tuple[float, float]:
    """phi_1, phi_2 of the AR(2) whose pole is at (f, zeta): z = exp(s/fs)."""
    z0 = complex(fzeta_to_z(f_hz, zeta, fs))
    return 2 * z0.real, -abs(z0) ** 2


def ar2(rng, shape, f_hz=44.0, zeta=0.05, fs=512.0, scale=1e-6, burn=1000):
    """AR(2) records of shape (..., N) driven by unit white noise, times ``scale`` [m]."""
    a1, a2 = ar2_coefficients(f_hz, zeta, fs)
    shape = tuple(np.atleast_1d(shape))
    e = rng.standard_normal(shape[:-1] + (shape[-1] + burn,))
    return lfilter([1.0], [1.0, -a1, -a2], e, axis=-1)[..., burn:] * scale


def rotor_record(rng, n, fs=512.0, f_hz=44.0, zeta=0.05, rpm=1500.0, rpm_end=None, unbalance=3.0,
                 harmonic2=0.0, pulse_width=0.6, scale=1e-6, forcing="input"):
    """AR(2) response to white noise plus a 1X (and 2X) component locked to the shaft angle, and a
    rectangular once-per-turn keyphasor (rising edge at angle 0 mod 2 pi).

    ``forcing="input"``: the unbalance is a force through the same dynamics as the noise (ARX with
    cos/sin(k angle) inputs is then the exact model); ``"output"``: an additive sinusoid (runout),
    the same thing at constant speed. ``unbalance`` is the rms of the 1X component over the rms of
    the noise response. Returns t, x, key, angle (true), response (noise part only)."""
    t = np.arange(n) / fs
    rpm_t = np.full(n, rpm) if rpm_end is None else np.linspace(rpm, rpm_end, n)
    angle = 2 * np.pi * np.cumsum(rpm_t / 60.0) / fs + 0.7
    burn = 1000
    a1, a2 = ar2_coefficients(f_hz, zeta, fs)
    e = rng.standard_normal(n + burn)
    resp = lfilter([1.0], [1.0, -a1, -a2], e)[burn:] * scale
    rms = resp.std()
    u = np.cos(angle - 0.4) + 0j
    if harmonic2:
        u2 = np.cos(2 * angle + 1.1)
    if forcing == "input":
        # steady-state gain of 1/A(z) at 1X, so that the output 1X rms is `unbalance * rms`
        w = 2 * np.pi * rpm_t[0] / 60.0 / fs
        g = abs(1.0 / (1 - a1 * np.exp(-1j * w) - a2 * np.exp(-2j * w)))
        f_in = unbalance * rms * np.sqrt(2) / g * u.real
        if harmonic2:
            g2 = abs(1.0 / (1 - a1 * np.exp(-2j * w) - a2 * np.exp(-4j * w)))
            f_in = f_in + harmonic2 * rms * np.sqrt(2) / g2 * u2
        pad = np.r_[np.zeros(burn), f_in]
        x = resp + lfilter([1.0], [1.0, -a1, -a2], pad)[burn:]
    elif forcing == "output":
        x = resp + unbalance * rms * np.sqrt(2) * u.real
        if harmonic2:
            x = x + harmonic2 * rms * np.sqrt(2) * u2
    else:
        raise ValueError(forcing)
    key = np.where(np.mod(angle, 2 * np.pi) < pulse_width, 5.0, 0.2)
    return {"t": t, "x": x, "key": key, "angle": angle, "response": resp}
