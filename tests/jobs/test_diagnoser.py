"""The diagnoser in process over a real store (both databases) and real Zenoh: a closed run is
queued, diagnosed by the code of `polewatch diagnose --measured`, reported once, published; a
healthy run gives `none` and no alarm; a bad run fails with its reason and the loop goes on;
the baseline is learned from the first healthy runs and then bounds the calibration.

The named-fault cases (the demo's machines, a 140 s run-up each) are `slow`. The fast ones use a
60 s run-up for the verdict (the shortest the diagnosis' thresholds are tuned for, as in
tests/diagnosis) and 30 s ones where only the plumbing is checked."""
from __future__ import annotations

import json
import time
from datetime import UTC, datetime

import pytest
from sqlalchemy import select

from schemas import keys
from schemas.bus import free_tcp_port, open_session
from schemas.models import DiagnosisMessage
from service.alarms import list_alarms
from service.jobs import baseline, closing, queue
from service.jobs.job import run_job
from service.jobs.runner import Diagnoser, DiagnoserConfig
from service.store import machine_models as mm
from service.store import models as m
from tests.helpers.wait import wait_until
from tests.jobs.conftest import HEAVY_DBS
from tests.jobs.simruns import store_run

NOW = datetime(2027, 1, 15, 9, 0, tzinfo=UTC)


def _bind(Session, run_id, baseline_runs=0, **kw):
    with Session() as s:
        mid = s.scalar(select(m.Run.machine_id).where(m.Run.id == run_id))
        v = mm.bind_model(s, mid, rig="seed-a", rig_toml=None, created_by="test", baseline_runs=baseline_runs,
                          now=NOW, **kw)
        s.commit()
        return mid, v.version


def _report(Session, run_id):
    with Session() as s:
        return s.scalar(select(m.DiagnosisReport).where(m.DiagnosisReport.run_id == run_id))


def _drain(d: Diagnoser, Session, timeout=300):
    def idle():
        with Session() as s:
            states = list(s.scalars(select(m.DiagnosisJob.state)))
        return states and not {"queued", "running"} & set(states) and d.busy == 0
    assert wait_until(idle, timeout, step=0.2)


@HEAVY_DBS
def test_a_healthy_run_is_diagnosed_once_reported_published_and_raises_no_alarm(Session):
    run_id = store_run(Session, "healthy", ramp_s=60.0)
    _bind(Session, run_id)
    port = free_tcp_port()
    bus = open_session("peer", listen=[f"tcp/127.0.0.1:{port}"])
    sub_s = open_session("peer", connect=[f"tcp/127.0.0.1:{port}"])
    got: list[DiagnosisMessage] = []
    sub = sub_s.declare_subscriber(keys.ALL_DIAGNOSES, lambda smp: got.append(
        DiagnosisMessage.model_validate_json(smp.payload.to_bytes())))
    d = Diagnoser(Session, DiagnoserConfig(poll_s=0.1), bus=bus)
    t0 = time.perf_counter()
    try:
        d.start()
        _drain(d, Session)
        assert wait_until(lambda: got, 10)
    finally:
        d.stop()
        sub.undeclare()
        sub_s.close()
        bus.close()
    print(f"\none diagnosis of a 60 s run-up: {d.stats.seconds_last:.1f} s (loop {time.perf_counter() - t0:.1f} s)")
    r = _report(Session, run_id)
    assert (r.kind, r.cause) == ("run", "none") and r.gain == r.body["gain"]
    body = r.body
    # the diagnose JSON, then curves and job (the #16 contract)
    assert {"residuals_nominal", "calibration", "candidates", "cause", "gain", "explanation", "info"} <= set(body)
    assert body["job"]["run_id"] == run_id and body["job"]["model_version"] == 1 and body["job"]["point"] == "p1"
    c = body["curves"]
    assert len(c["speed_rpm"]) == body["info"]["bands"] and c["candidate"] is None
    assert set(c["measured"]) >= {"amp_1x_m", "phase_1x_deg", "f1_hz", "zeta1"} and set(c["model"]) == set(c["measured"])
    assert 0 < max(c["speed_rpm"]) <= 7100 and all(0 <= p < 360 for p in c["measured"]["phase_1x_deg"] if p is not None)
    json.dumps(body, allow_nan=False)  # no NaN anywhere: JSON and jsonb have none
    with Session() as s:
        job = s.scalar(select(m.DiagnosisJob).where(m.DiagnosisJob.run_id == run_id))
        assert (job.state, job.report_id, job.attempts, job.model_version) == ("done", r.id, 1, 1)
        assert list_alarms(s, active_only=True) == []
    assert [(g.run_id, g.cause, g.machine, g.report_id) for g in got] == [(run_id, "none", "m1", r.id)]


def test_a_run_from_probes_at_45_deg_is_diagnosed_in_the_machine_axes(Session):
    """The archived channels are API 670 probes at +-45 deg from the vertical; the machine's model says
    so (probe_angles_deg [45, 135]): the diagnosis resolves x, y and gives what the x/y run gives."""
    plain = store_run(Session, "healthy", ramp_s=60.0, machine="m1")
    tilted = store_run(Session, "healthy", ramp_s=60.0, machine="m2", probe_angles_deg=(45.0, 135.0))
    _bind(Session, plain)
    _bind(Session, tilted, probe_angles_deg=(45.0, 135.0))
    d = Diagnoser(Session, DiagnoserConfig(poll_s=0.1)).start()
    try:
        _drain(d, Session)
    finally:
        d.stop()
    a, b = _report(Session, plain), _report(Session, tilted)
    assert b.body["info"]["input"]["probe_angles_deg"] == [45.0, 135.0]
    assert (a.cause, b.cause) == ("none", "none"), b.body["explanation"]
    # float32 archive of other channels: the same calibration within rounding, not bit for bit
    assert b.body["calibration"]["stiffness_scale"] == pytest.approx(a.body["calibration"]["stiffness_scale"], rel=1e-3)


@HEAVY_DBS
def test_a_bad_run_fails_with_its_reason_and_the_next_run_is_still_diagnosed(Session):
    short = store_run(Session, "healthy", ramp_s=12.0, machine="m1")  # too few bands above 8 Hz
    good = store_run(Session, "healthy", ramp_s=30.0, machine="m2")
    _bind(Session, short)
    _bind(Session, good)
    d = Diagnoser(Session, DiagnoserConfig(poll_s=0.1)).start()
    try:
        _drain(d, Session)
    finally:
        d.stop()
    with Session() as s:
        jobs = {j.run_id: j for j in s.scalars(select(m.DiagnosisJob))}
    assert jobs[short].state == "failed" and "record too short" in jobs[short].error and jobs[short].attempts == 1
    assert jobs[good].state == "done" and _report(Session, short) is None
    assert _report(Session, good).cause in ("none", "unexplained")  # a 30 s healthy run-up: only the plumbing here


def test_machines_without_a_model_are_closed_but_not_queued(Session):
    run_id = store_run(Session, "healthy", ramp_s=12.0)
    got = closing.close_runs(Session, now=NOW)
    assert [(c.run_id, c.queued) for c in got] == [(run_id, False)]
    assert closing.close_runs(Session, now=NOW) == []  # closed once
    with Session() as s:
        assert s.scalar(select(m.DiagnosisJob)) is None and s.get(m.Run, run_id).closed


def _fake_done(Session, run_id, version, cause, stiffness, damping, baseline=False):
    """A finished job and its report as run_job leaves them (no diagnosis run: the baseline logic only)."""
    with Session() as s:
        mid = s.scalar(select(m.Run.machine_id).where(m.Run.id == run_id))
        queue.enqueue(s, run_id, mid, now=NOW)
        rep = m.DiagnosisReport(machine_id=mid, run_id=run_id, kind="run", cause=cause, gain=0.0, summary="",
                                body={"calibration": {"stiffness_scale": stiffness, "damping_scale": damping},
                                      "job": {"baseline": baseline}}, created_at=NOW)
        s.add(rep)
        s.flush()
        job = s.scalar(select(m.DiagnosisJob).where(m.DiagnosisJob.run_id == run_id))
        job.state, job.report_id, job.model_version = "done", rep.id, version
        s.commit()


def test_the_baseline_is_learned_once_from_the_first_healthy_runs(Session):
    from service.jobs.job import _maybe_learn_baseline

    runs = [store_run(Session, "healthy", ramp_s=12.0, seed=1, t_offset_ns=k * 100 * 10**9, seq0=1000 * k)
            for k in range(4)]
    mid, version = _bind(Session, runs[0], baseline_runs=2)
    _fake_done(Session, runs[0], version, "preload", 1.5, 3.0)  # not healthy: not a baseline run
    _fake_done(Session, runs[1], version, "none", 1.04, 2.0)
    with Session() as s:
        _maybe_learn_baseline(s, mm.active_model(s, mid), NOW)
        s.commit()
        assert mm.active_model(s, mid).calibration["status"] == "pending"  # one healthy run of two
    _fake_done(Session, runs[2], version, "none", 1.0, 1.0)
    _fake_done(Session, runs[3], version, "none", 9.0, 9.0)
    with Session() as s:
        _maybe_learn_baseline(s, mm.active_model(s, mid), NOW)
        s.commit()
        v = mm.active_model(s, mid)
    cal = v.calibration
    assert cal["status"] == "calibrated" and v.calibration_runs == runs[1:3] and cal["runs"] == runs[1:3]
    assert cal["stiffness_scale"] == pytest.approx(1.02) and cal["damping_scale"] == pytest.approx(1.5)
    b = baseline.bounds(cal)
    f = (1.04 ** 0.5 + 1.0) / 2  # median of sqrt(stiffness scale): the f0 factor
    # +-max(3 %, 2 x the runs' spread of sqrt(stiffness) about their median, ~1 %)
    assert b.f0 == pytest.approx((f * 0.97, f * 1.03), rel=1e-9) and b.zeta == pytest.approx((1.5 / 1.6, 1.5 * 1.6))
    with Session() as s:  # written once: a second learn changes nothing
        assert not mm.set_baseline(s, v.id, {"stiffness_scale": 5.0}, [runs[3]])
    assert baseline.bounds({"status": "pending", "baseline_runs": 2}) is None


@HEAVY_DBS
def test_explicit_baseline_runs_are_calibrated_first_then_bound_the_diagnosis(Session):
    run_id = store_run(Session, "healthy", ramp_s=30.0)
    mid, version = _bind(Session, run_id, baseline_runs=[run_id])
    closing.close_runs(Session, now=NOW)
    out = run_job(Session, queue.claim(Session, "t", lease_s=60, now=datetime.now(UTC)))
    with Session() as s:
        v = mm.active_model(s, mid)
    assert v.calibration["status"] == "calibrated" and v.calibration_runs == [run_id] and v.version == version
    f_base = v.calibration["stiffness_scale"] ** 0.5
    body = _report(Session, run_id).body
    assert out.state == "done" and body["job"]["baseline"] is True
    lo, hi = body["job"]["bounds"]["f0"]
    assert (lo, hi) == pytest.approx((f_base * 0.97, f_base * 1.03))  # one run: no spread, +-3 %
    f = body["calibration"]["stiffness_scale"] ** 0.5
    assert lo - 1e-9 <= f <= hi + 1e-9  # the run's own calibration stayed inside the baseline's bounds


@pytest.mark.slow
@pytest.mark.parametrize("kind,cause", [
    # mill-3's 40 N preload: named preload (gain 0.78, held-out error 3.26 -> 0.70) but, since the second
    # mode became the default (24 Dec 2026), its healthy-model calibration is worse on the held-out bands
    # than the nominal model by 0.08 more than the 10 % allowed (3.62 against 3.22), so no verdict rests
    # on it: unexplained (bench/diagnose_fe.py's FE record of the same fault and seed is named preload: borderline)
    pytest.param("preload", "preload", marks=pytest.mark.xfail(
        reason="40 N preload of the FE demo rotor: its calibration is worse than the nominal model by just over the "
               "allowance since the second mode is the default, so unexplained (docs/diagnosis.md, #14, #16)")),
    # the FE rotor's supports at kx/ky 1.2 split the probe's first mode by ~0.4 Hz (1 %): named
    # looseness (gain 0.15), the one-sided stiffness loss of the catalog tying with the anisotropy
    pytest.param("anisotropy", "support_anisotropy", marks=pytest.mark.xfail(
        reason="support anisotropy 1.2 of the FE demo rotor: named looseness (the anisotropy / looseness split "
               "confusion, docs/diagnosis.md, #14)")),
    ("healthy", "none")])
def test_the_demo_machines_hidden_faults_are_named(Session, kind, cause):
    # the demo's rotors (rig seed-a FE model; mill-3 40 N preload +y, pump-2 supports kx/ky 1.2), 140 s run-up
    run_id = store_run(Session, kind, ramp_s=140.0, seed=11)
    _bind(Session, run_id)
    d = Diagnoser(Session, DiagnoserConfig(poll_s=0.1)).start()
    try:
        _drain(d, Session, timeout=900)
    finally:
        d.stop()
    r = _report(Session, run_id)
    print(f"\n{kind}: {r.cause} (gain {r.gain:.2f}) in {r.body['job']['seconds']:.1f} s")
    assert r.cause == cause, r.body["explanation"]
    with Session() as s:
        active = list_alarms(s, active_only=True)
    assert [(a.kind.value, a.class_name) for a in active] == ([] if cause == "none" else [("diagnosis", cause)])
