"""Jeffcott rotor (disk at mid-span of a nearly massless shaft): closed-form critical speed and peak."""
import numpy as np

from service.physics import campbell, simulate_run, unbalance_response
from service.physics.rig import Disk, Rig, Support, Unbalance

E, D, SPAN, MASS, ZETA = 2.1e11, 0.01, 0.5, 1.0, 0.03
I_SEC = np.pi * D**4 / 64
K = 48 * E * I_SEC / SPAN**3  # simply supported beam, central load
WN = np.sqrt(K / MASS)
ME = 1e-3 * 0.01  # 1 g at 10 mm


def jeffcott_rig() -> Rig:
    c = 2 * ZETA * np.sqrt(K * MASS)
    rigid = dict(kxx=1e11, kyy=1e11)
    return Rig(name="jeffcott", lengths=(SPAN / 10,) * 10, diameters=(D,) * 10, E=E, G=E / 2.6, rho=1.0, shear=False,
               disks=(Disk(6, MASS, 1e-7, 1e-7),),
               supports=(Support(1, **rigid), Support(11, **rigid), Support(6, cxx=c, cyy=c)),
               unbalances=(Unbalance(6, 1e-3, 0.01),), probe_node=6)


def test_critical_speed_is_sqrt_k_over_m():
    c = campbell(jeffcott_rig(), [0.0], n_modes=2)
    np.testing.assert_allclose(c.freq_hz[0, 0], WN * np.sqrt(1 - ZETA**2) / (2 * np.pi), rtol=2e-3)
    np.testing.assert_allclose(c.zeta[0, 0], ZETA, rtol=1e-2)


def test_bode_peak_amplitude_and_speed():
    e = ME / MASS
    sp = np.linspace(0.9, 1.1, 2001) * WN * 60 / (2 * np.pi)
    _, X, Y = unbalance_response(jeffcott_rig(), sp, node=6)
    i = np.argmax(np.abs(X))
    # |X| = e r^2 / sqrt((1 - r^2)^2 + (2 zeta r)^2); max at r = 1 / sqrt(1 - 2 zeta^2): e / (2 zeta sqrt(1 - zeta^2))
    np.testing.assert_allclose(np.abs(X[i]), e / (2 * ZETA * np.sqrt(1 - ZETA**2)), rtol=3e-3)
    np.testing.assert_allclose(sp[i] * 2 * np.pi / 60, WN / np.sqrt(1 - 2 * ZETA**2), rtol=2e-3)
    np.testing.assert_allclose(np.abs(Y), np.abs(X), rtol=1e-9)  # isotropic: circular orbit


def test_transient_steady_run_at_critical_reaches_the_analytic_amplitude():
    rpm = WN * 60 / (2 * np.pi)
    rec = simulate_run(jeffcott_rig(), "steady", rpm_max=rpm, duration=3.0, fs=1024, force_noise=0.0)
    tail = rec.x[-1024:]
    amp = 0.5 * (tail.max() - tail.min())
    np.testing.assert_allclose(amp, ME / MASS / (2 * ZETA), rtol=1e-2)  # r = 1: e / (2 zeta)
