"""An independently written rotor generator for the diagnosis tests (shares no code with the candidates).

A Jeffcott rotor per unit mass, fixed frame u = (x horizontal, y vertical) [m]:

    u'' + 2 zeta w0 u' + diag(wx^2, wy^2) u = e (W^2 (cos phi, sin phi) + W' (sin phi, -cos phi))
                                              + f_crack(u, phi) - (0, g) + w(t)

integrated by velocity Verlet (Stormer, 2nd order; the diagnosis' model uses RK4) with ``sub``
steps per output sample and the speed ramped linearly, not per sample. The breathing crack
(Mayes & Davies) softens the rotor along the rotating crack direction n = (cos phi, sin phi) by
the fraction ``crack`` while it is open, f = (1 + cos(phi - phi_c)) / 2 with the crack opening
when it faces the static sag: f_crack = crack w0^2 f (u . n) n. With the gravity sag g / w0^2 the
stiffness variation at 1X, and the sag it multiplies, excite 2X, which resonates at half the critical
speed: a fault outside the diagnosis catalog.

Sensor noise is coloured: white plus a lightly damped second-order resonance at ``noise_hz``
(a probe driver's ringing, mains pick-up) when ``noise_hz < fs / 2``.
"""
from __future__ import annotations

import numba
import numpy as np

__all__ = ["run_up"]


@numba.njit(cache=True)
def _verlet(n, fs, sub, w_max, T, wx2, wy2, c, e, crack, g, wn):
    out = np.empty((n, 2))
    h = 1.0 / (fs * sub)
    x = 0.0
    y = -g / wy2
    vx = 0.0
    vy = 0.0
    phi = 0.0
    t = 0.0
    w0sq = 0.5 * (wx2 + wy2)
    for i in range(n):
        out[i, 0] = x
        out[i, 1] = y
        for _ in range(sub):
            W = w_max * min(t / T, 1.0)
            dW = w_max / T if t < T else 0.0
            cph, sph = np.cos(phi), np.sin(phi)
            ax = e * (W * W * cph + dW * sph) - c * vx - wx2 * x + wn[i, 0]
            ay = e * (W * W * sph - dW * cph) - c * vy - wy2 * y - g + wn[i, 1]
            if crack > 0.0:
                f = 0.5 * (1.0 - sph)  # open when the crack faces the sag (phi = -pi/2)
                un = x * cph + y * sph
                ax += crack * w0sq * f * un * cph
                ay += crack * w0sq * f * un * sph
            # velocity Verlet with the acceleration's velocity term lagged (explicit)
            vx_h = vx + 0.5 * h * ax
            vy_h = vy + 0.5 * h * ay
            x += h * vx_h
            y += h * vy_h
            t += h
            phi += h * W + 0.5 * h * h * dW
            W2 = w_max * min(t / T, 1.0)
            cph, sph = np.cos(phi), np.sin(phi)
            bx = e * (W2 * W2 * cph + dW * sph) - c * vx_h - wx2 * x + wn[i, 0]
            by = e * (W2 * W2 * sph - dW * cph) - c * vy_h - wy2 * y - g + wn[i, 1]
            if crack > 0.0:
                f = 0.5 * (1.0 - sph)
                un = x * cph + y * sph
                bx += crack * w0sq * f * un * cph
                by += crack * w0sq * f * un * sph
            vx = vx_h + 0.5 * h * bx
            vy = vy_h + 0.5 * h * by
    return out


def run_up(fs: float = 1024.0, duration: float = 60.0, *, f0: float = 43.0, split: float = 0.0,
           zeta: float = 0.05, rpm_max: float = 7000.0, e: float = 2.0e-5, crack: float = 0.0,
           gravity: float = 0.0, force_noise: float = 0.3, sensor_noise: float = 0.1e-6,
           noise_hz: float = 391.0, seed: int = 0, sub: int = 8) -> dict[str, np.ndarray]:
    """A startup 0 -> ``rpm_max`` over ``duration`` s: ``{"t", "x", "y", "key"}`` (SI).

    f0 [Hz] mean first mode, ``split`` relative (fx = f0 (1 + split), fy = f0 (1 - split)), e [m]
    unbalance radius, force_noise [m/s^2] white per sample, sensor_noise [m] sd of each noise part.
    """
    rng = np.random.default_rng(seed)
    n = int(round(duration * fs))
    w0 = 2 * np.pi * f0
    wx2, wy2 = (w0 * (1 + split)) ** 2, (w0 * (1 - split)) ** 2
    # force noise density independent of fs: sd per sample ~ sqrt(fs)
    wn = force_noise * np.sqrt(fs / 512.0) * rng.standard_normal((n, 2))
    xy = _verlet(n, float(fs), int(sub), rpm_max * 2 * np.pi / 60, float(duration), wx2, wy2,
                 2 * zeta * w0, e, crack, gravity, wn)
    t = np.arange(n) / fs
    W = rpm_max * 2 * np.pi / 60 * np.minimum(t / duration, 1.0)
    phi = np.concatenate(([0.0], np.cumsum(0.5 * (W[1:] + W[:-1])) / fs))
    turns = np.floor(phi / (2 * np.pi))
    key = np.concatenate(([0.0], (np.diff(turns) > 0).astype(float)))
    noise = sensor_noise * rng.standard_normal((2, n))
    if noise_hz < 0.5 * fs:
        from scipy import signal

        r, th = 0.995, 2 * np.pi * noise_hz / fs
        ring = signal.lfilter([1.0], [1.0, -2 * r * np.cos(th), r * r], rng.standard_normal((2, n)), axis=-1)
        noise += sensor_noise * ring / ring.std()
    return {"t": t, "x": xy[:, 0] + noise[0], "y": xy[:, 1] + noise[1], "key": key}
