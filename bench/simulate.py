"""Benchmark: 140 s seed-a startup (0 -> 7000 rpm) at fs 512 output; prints one JSON line.

Timed in the same process (CPU seconds, the machine is shared): our reduced model with the linear
bronze bearings and with the nonlinear short bearing at node 15 (``oil_whirl:model=short``), and ROSS
``run_time_response`` on the same rotor (tests/physics/ross_peer.py) with the same unbalance force and
run-up, at the same 512 Hz time grid. Accuracy: waveform error at the probe (node 15, x) over the 1X
resonance window against a fine-step reference (30 modes instead of 12, 64 trapezoidal steps per
sample, speed refreshed every sample, started from rest 5 s before the window); for the nonlinear case
the reference is the same model at 64 steps per sample.

    .venv/bin/python bench/simulate.py [--quick]   (--quick: a 10 s startup instead of 140 s, a smoke run)
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests" / "physics")]

from service.physics import OilWhirl, RotorStream, SpeedProfile, build_model, campbell, simulate_run  # noqa: E402

FS, T_RUN, RPM_MAX = 512.0, 140.0, 7000.0
PROFILE = SpeedProfile.named("startup", RPM_MAX, T_RUN)


def cpu(fn, label=""):
    t0, w0 = time.process_time(), time.perf_counter()
    out = fn()
    c, w = time.process_time() - t0, time.perf_counter() - w0
    print(f"{label}: cpu {c:.2f} s, wall {w:.2f} s", file=sys.stderr)
    return out, c, w


def window_run(rig, faults, t0, t1, **kw):
    """Probe x from t0 to t1 [s] of the startup, starting from rest at t0 with the right shaft angle."""
    st = RotorStream(rig, PROFILE, FS, faults=faults, force_noise=0.0, **kw)
    st.t = t0
    st.phi = 0.5 * RPM_MAX * 2 * np.pi / 60 / T_RUN * t0**2
    st._phi_prev = st.phi
    return st.next(int(round((t1 - t0) * FS)))["x"]


def rel_err(a, ref):
    return float(np.sqrt(np.mean((a - ref) ** 2)) / np.sqrt(np.mean(ref**2)))


def peak_err(a, ref):
    return float(abs(np.abs(a).max() - np.abs(ref).max()) / np.abs(ref).max())


def ross_run(t_end):
    import contextlib
    import io

    from ross_peer import import_ross, ross_rotor

    with contextlib.redirect_stdout(io.StringIO()):  # ROSS's dependencies print banners on import
        if import_ross() is None:
            return None
    model = build_model("seed-a")
    rot = ross_rotor("seed-a")
    t = np.arange(int(round(t_end * FS))) / FS
    om = PROFILE.omega(t)
    phi = 0.5 * RPM_MAX * 2 * np.pi / 60 / T_RUN * t**2
    dom = np.gradient(om, t)
    F = np.zeros((len(t), rot.ndof))
    for u in model.rig.unbalances:
        me, a = u.mass * u.radius, u.phase
        F[:, 6 * (u.node - 1) + 0] += me * (om**2 * np.cos(phi + a) + dom * np.sin(phi + a))
        F[:, 6 * (u.node - 1) + 1] += me * (om**2 * np.sin(phi + a) - dom * np.cos(phi + a))
    with contextlib.redirect_stdout(io.StringIO()):
        res, c, w = cpu(lambda: rot.run_time_response(om, F, t), "ross")
    return t, res.yout[:, 6 * (model.probe_node - 1) + 0], c, w


def main(quick: bool = False) -> dict:
    global T_RUN, PROFILE
    if quick:  # smoke run: the same steps on a 10 s startup (resonance at 3.2 s)
        T_RUN = 10.0
        PROFILE = SpeedProfile.named("startup", RPM_MAX, T_RUN)
    f1 = campbell("seed-a", [0.0], n_modes=1).freq_hz[0, 0]
    t_res = f1 * 60 / RPM_MAX * T_RUN
    # comparison window around the 1X resonance, on the output sample grid (a fraction of a sample
    # of misalignment at 38 Hz would read as a few per cent of waveform error)
    w0, w1 = np.round((t_res - 2.0) * FS) / FS, np.round((t_res + 2.0) * FS) / FS
    start = max(0.0, w0 - 5.0)  # from rest: 7.8 time constants of the first mode before the window (quick: from t = 0)
    simulate_run("seed-a", duration=0.1)  # numba compile outside the timing
    simulate_run("seed-a", duration=0.1, faults=[OilWhirl(model="short")])
    lin, c_lin, wall_lin = cpu(lambda: simulate_run("seed-a", PROFILE, duration=T_RUN, fs=FS, force_noise=0.0), "ours linear")
    nl, c_nl, wall_nl = cpu(lambda: simulate_run("seed-a", PROFILE, duration=T_RUN, fs=FS, force_noise=0.0,
                                                 faults=[OilWhirl(model="short")]), "ours nonlinear")
    i0, i1 = int(round(w0 * FS)), int(round(w1 * FS))
    ref_lin = cpu(lambda: window_run("seed-a", (), start, w1, n_modes=30, substeps=64, refresh=1),
                  "reference linear")[0][-(i1 - i0):]
    out = {
        "bench": f"simulate seed-a startup {T_RUN:g} s fs 512",
        "resonance_s": round(float(t_res), 2), "window_s": [round(float(w0), 3), round(float(w1), 3)],
        "linear": {"cpu_s": round(c_lin, 3), "wall_s": round(wall_lin, 3), "err_rms": rel_err(lin.x[i0:i1], ref_lin),
                   "err_peak": peak_err(lin.x[i0:i1], ref_lin)},
    }
    # nonlinear: same model and window, fine step (the unloaded short bearing whirls: compare on the window)
    nl_win = window_run("seed-a", [OilWhirl(model="short")], start, w1)[-(i1 - i0):]
    ref_nl = cpu(lambda: window_run("seed-a", [OilWhirl(model="short")], start, w1, substeps=64, refresh=1),
                 "reference nonlinear")[0][-(i1 - i0):]
    out["nonlinear_short"] = {"cpu_s": round(c_nl, 3), "wall_s": round(wall_nl, 3), "err_rms": rel_err(nl_win, ref_nl),
                              "err_peak": peak_err(nl_win, ref_nl)}
    r = None if quick else ross_run(T_RUN)  # ROSS's fixed cost (~8 s CPU) is more than a smoke run may take
    if r is None:
        out["ross"] = "skipped (--quick)" if quick else "not importable"
    else:
        t, xr, c, w = r
        scale = T_RUN / (t[-1] + 1 / FS)  # 1 unless ROSS ran a part of the run
        out["ross"] = {"cpu_s": round(c * scale, 3), "wall_s": round(w * scale, 3), "extrapolated": bool(scale != 1.0),
                       "err_rms": rel_err(xr[i0:i1], ref_lin), "err_peak": peak_err(xr[i0:i1], ref_lin)}
        out["speedup_linear_vs_ross_cpu"] = round(c * scale / c_lin, 2)
        out["speedup_nonlinear_vs_ross_cpu"] = round(c * scale / c_nl, 2)
    return out


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="10 s startup (smoke run, seconds)")
    print(json.dumps(main(quick=ap.parse_args().quick)))
