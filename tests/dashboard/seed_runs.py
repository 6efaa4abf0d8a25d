"""Runs, 1X vectors, a bound model and a stored diagnosis for the run page, on top of seed_fleet.

pump-1's second startup (run key ``pump-1-r2``) gets per window 1X vectors of a Jeffcott rotor
(known answers: amplitude ``E r^2 / sqrt((1 - r^2)^2 + (2 zeta r)^2)``, phase lag
``atan2(2 zeta r, 1 - r^2)``, r = running speed / natural frequency), a done diagnosis job and a
report whose body is a real ``diagnose_record`` output (tests/dashboard/diagnosis_body.json: a
hidden preload on seed-a, seed 3) plus ``curves`` and ``job`` as the #16 contract says. The first
startup (``pump-1-r1``) has a queued job and no report. fan-2's coastdown gets the complete body
the diagnoser stores (tests/dashboard/diagnosis_body_real.json: ``service.jobs.body.report_body`` of
the same case, with the real per-band curves, nulls included), so the page is also checked on what
the diagnoser writes, not only on the hand-made curves.
"""
from __future__ import annotations

import copy
import json
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from sqlalchemy import select

from service.store import models as m
from service.store.diagnoses import save_run_report
from service.store.machine_models import bind_model
from service.store.orders import insert_order_rows

BODY = json.loads((Path(__file__).with_name("diagnosis_body.json")).read_text())
REAL_BODY = json.loads((Path(__file__).with_name("diagnosis_body_real.json")).read_text())
E_M = 5e-6  # unbalance response scale [m]
MEAS = {"f0_hz": 40.0, "zeta": 0.05}  # what the 1X vectors of the run are built from
MODEL = {"f0_hz": 44.0, "zeta": 0.04}  # the calibrated model's curve (a visible mismatch)
CAND = {"f0_hz": 40.5, "zeta": 0.05}  # the named cause's extension: close to the measurement
BAND_RPM = [800.0 + 400.0 * i for i in range(13)]  # 800 ... 5600 rpm


def jeffcott(rpm, f0_hz: float, zeta: float) -> tuple[np.ndarray, np.ndarray]:
    """(amplitude [m], phase lag [deg] in [0, 180)) of the 1X unbalance response."""
    r = np.asarray(rpm, float) / 60.0 / f0_hz
    amp = E_M * r**2 / np.sqrt((1 - r**2) ** 2 + (2 * zeta * r) ** 2)
    return amp, np.degrees(np.arctan2(2 * zeta * r, 1 - r**2))


def _side(p: dict, f_slope: float = 0.0) -> dict:
    """x under the plain keys, y (0.8 x the amplitude, 90 deg more lag, first mode 1.3 Hz lower, as
    the seeded y vectors and poles) under the ``_y`` keys: service/jobs/body.py's layout."""
    amp, ph = jeffcott(BAND_RPM, p["f0_hz"], p["zeta"])
    f = [p["f0_hz"] + f_slope * (r - 800.0) for r in BAND_RPM]
    return {"amp_1x_m": amp.tolist(), "phase_1x_deg": ph.tolist(), "f1_hz": f, "zeta1": [p["zeta"]] * len(BAND_RPM),
            "amp_1x_y_m": (0.8 * amp).tolist(), "phase_1x_y_deg": (ph + 90.0).tolist(), "f1_y_hz": [v - 1.3 for v in f],
            "zeta1_y": [p["zeta"] - 0.005] * len(BAND_RPM)}


def curves() -> dict:
    meas = _side(MEAS, 2e-4)
    meas["f1_hz"][3] = None  # a band without an estimate (NaN -> null): the page must leave a gap
    return {"speed_rpm": BAND_RPM, "measured": meas, "model": _side(MODEL), "candidate": _side(CAND)}


def _run(session, key: str) -> m.Run:
    return session.execute(select(m.Run).where(m.Run.run_key == key)).scalar_one()


def seed_runs(session) -> dict:
    """Writes 1X vectors of pump-1-r2, a model version, jobs and the r2 report; returns what the
    tests compare against."""
    r1, r2 = _run(session, "pump-1-r1"), _run(session, "pump-1-r2")
    r1.closed = r2.closed = True
    windows = session.execute(select(m.Window).where(m.Window.run_id == r2.id).order_by(m.Window.t0_ns)).scalars().all()
    orders, rows = [], []
    for w in windows:
        amp, ph = (float(v) for v in jeffcott(w.speed_rpm, MEAS["f0_hz"], MEAS["zeta"]))
        for ch, scale in (("x", 1.0), ("y", 0.8)):
            a, lag = amp * scale, np.radians(ph + (0.0 if ch == "x" else 90.0))
            common = dict(window_id=w.id, machine_id=r2.machine_id, point_id=w.point_id, run_id=r2.id, t_ns=w.t0_ns,
                          speed_rpm=w.speed_rpm, ok=True, channel=ch)
            for k, ak in ((1, a), (2, 0.1 * a)):
                h = ak * np.exp(-1j * k * lag)  # phase lag: phi = -arg H (schemas/orders.py)
                rows.append(dict(common, order_n=k, re=h.real, im=h.imag, amp_m=ak, phase_rad=float(k * lag % (2 * np.pi)),
                                 amp_sd=0.02 * ak, phase_sd=0.01))
            orders.append({"window_id": w.id, "channel": ch, "speed_rpm": w.speed_rpm, "amp_m": a,
                           "phase_deg": float(np.degrees(lag % (2 * np.pi)))})
    insert_order_rows(session, rows)
    now = datetime(2027, 1, 15, 8, 0, tzinfo=UTC)
    bind_model(session, r2.machine_id, rig="seed-a", rig_toml=None, created_by="seed-engineer",
               comment="seeded for the dashboard", now=now)
    body = copy.deepcopy(BODY)
    body["curves"] = curves()
    body["job"] = {"run_id": r2.id, "model_version": 1, "reference_run_id": None}
    report_id = save_run_report(session, machine_id=r2.machine_id, run_id=r2.id, cause=body["cause"], gain=body["gain"],
                                summary=f"{body['cause']} (gain {body['gain']:.2f})", body=body, now=now)
    session.add(m.DiagnosisJob(run_id=r2.id, machine_id=r2.machine_id, state="done", attempts=1, model_version=1,
                               created_at=now, started_at=now, finished_at=now, report_id=report_id))
    session.add(m.DiagnosisJob(run_id=r1.id, machine_id=r1.machine_id, state="queued", model_version=1, created_at=now))
    fan = _run(session, "fan-2-r1")
    fan.closed = True
    real = copy.deepcopy(REAL_BODY)
    real["job"] = {"run_id": fan.id, "model_version": None, "reference_run_id": None}
    fan_report = save_run_report(session, machine_id=fan.machine_id, run_id=fan.id, cause=real["cause"], gain=real["gain"],
                                 summary=f"{real['cause']} (gain {real['gain']:.2f})", body=real, now=now)
    session.add(m.DiagnosisJob(run_id=fan.id, machine_id=fan.machine_id, state="done", attempts=1, created_at=now,
                               started_at=now, finished_at=now, report_id=fan_report))
    session.commit()
    return {"r1": r1.id, "r2": r2.id, "machine_id": r2.machine_id, "orders": orders, "body": body,
            "windows": [w.id for w in windows], "report_id": report_id, "fan_run": fan.id, "fan_body": real}
