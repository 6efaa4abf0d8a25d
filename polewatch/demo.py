"""The embedded default: the whole pipeline in one process.

Zenoh in peer mode on 127.0.0.1 only (no scouting), a SQLite file under ./var/, simulated machines
cycling startup 0 -> 7000 rpm in 140 s, hold, coastdown (time compressed by ``speedup``), the
worker estimating ARX poles per window, and the API on http://127.0.0.1:8000.
"""
from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

log = logging.getLogger("polewatch.demo")

# Three machines built like the seed's rig A: a healthy one, one with anisotropic supports, and one
# with a 40 N vertical preload that stiffens its first mode in y (37.4 -> ~44 Hz), so the
# healthy-region rule raises an alarm on it.
# (name, FE-model faults, Jeffcott natural frequency [Hz] for the light-weight model)
def demo_machines() -> tuple:
    # imported here, not at module level: importing polewatch.demo does not load the FE model (numba)
    from service.physics.faults import Preload, SupportAnisotropy

    return (
        ("fan-1", (), 37.4),
        ("pump-2", (SupportAnisotropy(ratio=1.2),), 37.4),
        ("mill-3", (Preload(force=40.0, direction=math.pi / 2),), 44.0),  # +y
    )
POINT = "brg-right"


@dataclass
class DemoConfig:
    site: str = "demo"
    machines: int = 3
    speedup: float = 5.0
    duration: float | None = None
    host: str = "127.0.0.1"
    port: int = 8000
    var_dir: Path = Path("var")
    fs: float = 512.0
    window: int = 512
    seed: int = 1
    api: bool = True
    model: str = "fe"  # "fe": FE rotor of rig seed-a (service.physics); "jeffcott": disk on a shaft
    diagnoser: bool = True  # `polewatch diagnoser` beside the demo: every run diagnosed against seed-a
    drain_s: float = 0.0  # at the end, wait up to this long for the queued diagnoses before stopping


@dataclass
class DemoSummary:
    windows_published: int = 0
    windows_stored: int = 0
    poles_stored: int = 0
    alarms_raised: int = 0
    malformed: int = 0
    per_machine: dict = field(default_factory=dict)
    diagnoses: dict = field(default_factory=dict)  # machine -> ["startup 63-7005 rpm: preload (gain 0.74)", ...]
    diagnosis_jobs: dict = field(default_factory=dict)  # state -> jobs


def _issued(counters: dict) -> int:
    """Distinct windows an agent gave a seq (resends not counted)."""
    agent = counters.get("agent")
    return 0 if agent is None or agent.last_seq is None else agent.last_seq - agent.first_seq + 1


def _count(session_factory, model) -> int:
    from sqlalchemy import func, select

    with session_factory() as s:
        return int(s.scalar(select(func.count()).select_from(model)))


def run_demo(cfg: DemoConfig, stop: threading.Event | None = None, on_ready=None) -> DemoSummary:
    """Run until ``cfg.duration`` seconds have passed or ``stop`` is set; return the summary."""
    from schemas.bus import free_tcp_port, open_session
    from service.ident import IdentConfig
    from service.store import models
    from service.store.db import init_db, make_engine, session_factory
    from service.worker import BatchedSink, Worker

    stop = stop or threading.Event()
    cfg.var_dir.mkdir(parents=True, exist_ok=True)
    db_file = cfg.var_dir / "demo.db"
    # the demo starts from an empty store each run, and so do its edge buffers (their seqs)
    for suffix in ("", "-wal", "-shm"):
        Path(f"{db_file}{suffix}").unlink(missing_ok=True)
    for old in (cfg.var_dir / "edge").glob(f"{cfg.site}-*.sqlite*"):
        old.unlink()
    db_url = f"sqlite:///{db_file}"
    engine = make_engine(db_url)
    init_db(engine)
    sf = session_factory(engine)

    _default_rules(sf, cfg)
    if cfg.diagnoser:
        _bind_models(sf, cfg)
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    hub = open_session("peer", listen=[endpoint])
    # The probe sees more than one mode of the FE rotor: over-order and let MDL pick (design.md sec. 2)
    from service.ingest.admission import Admission, AdmissionConfig
    from service.ingest.known import known_loader

    admission = Admission(AdmissionConfig(register="auto"), known_loader(sf))  # the demo's machines register themselves
    worker = Worker(hub, BatchedSink(sf), ident=IdentConfig(order="auto", harmonics=2, forgetting=0.998),
                    admission=admission).start()

    diagnoser = _start_diagnoser(cfg, db_url, endpoint) if cfg.diagnoser else None
    server = token = api_thread = None
    if cfg.api:
        server, api_thread, token = _start_api(cfg, db_url, endpoint, sf)

    agents: list[tuple[str, threading.Thread, dict]] = []
    if cfg.model not in ("fe", "jeffcott"):
        raise ValueError(f"demo model must be 'fe' or 'jeffcott', not {cfg.model!r}")
    for i, (name, faults, f_n) in enumerate(demo_machines()[: cfg.machines]):
        counters: dict = {}
        rotor = _rotor(cfg, faults, f_n, cfg.seed + i)
        rotor.next(8)  # compile the model's kernels now, so --duration counts flowing time
        args = (cfg, name, rotor, endpoint, stop, counters)
        th = threading.Thread(target=_sim_agent, args=args, name=f"edge-{name}", daemon=True)
        th.start()
        agents.append((name, th, counters))

    if on_ready:
        on_ready({"api": f"http://{cfg.host}:{cfg.port}", "token": token, "zenoh": endpoint, "db": db_url})
    t_end = None if cfg.duration is None else time.monotonic() + cfg.duration
    try:
        while not stop.is_set() and (t_end is None or time.monotonic() < t_end):
            stop.wait(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        stop.set()
        for _, th, _ in agents:
            th.join(15)
        worker.wait_idle(30)
        if diagnoser is not None:
            _stop_diagnoser(diagnoser, sf, cfg.drain_s)
        summary = DemoSummary(
            windows_published=sum(_issued(c) for _, _, c in agents),
            windows_stored=_count(sf, models.Window),
            poles_stored=_count(sf, models.Pole),
            alarms_raised=worker.stats.alarms,
            malformed=worker.stats.malformed + admission.stats.malformed,  # refused before the queue
            per_machine={name: _issued(c) for name, _, c in agents},
        )
        if cfg.diagnoser:
            summary.diagnoses, summary.diagnosis_jobs = _diagnoses(sf)
        if server is not None and api_thread is not None:
            from service.api.app import stop_streams

            stop_streams(server.config.app)  # open SSE streams would hold the server otherwise
            server.should_exit = True
            # Wait for the API's shutdown (its Zenoh session, its threads): a native library still
            # tearing down while the interpreter finalises is what crashed the demo at exit.
            api_thread.join(15)
        worker.stop()
        hub.close()
        engine.dispose()
    return summary


def _default_rules(sf, cfg: DemoConfig) -> None:
    """What a plant gets out of the box: a healthy region around the model's first mode, and a
    damping floor (stability). Fleet-wide rules, first mode only, above slow roll."""
    from schemas.alarms import AlarmRuleIn, Ellipse, RuleKind, RuleSpec
    from service.alarms import create_rule

    f1 = 37.4
    if cfg.model == "fe":
        from service.physics import campbell

        c = campbell("seed-a", [0.0])
        f1 = float(c.freq_hz[0, 0])
    with sf() as s:
        create_rule(s, AlarmRuleIn(name="first mode: healthy region", spec=RuleSpec(
            kind=RuleKind.region, mode=0, rpm_min=600.0, region=Ellipse(center=(f1, 0.012), axes=(2.0, 0.03)),
            sense="leave", on_delay_s=2.0, off_delay_s=5.0)))
        create_rule(s, AlarmRuleIn(name="first mode: damping floor", spec=RuleSpec(
            kind=RuleKind.damping_floor, mode=0, rpm_min=600.0, alert=0.002, on_delay_s=2.0)))
        s.commit()


def _bind_models(sf, cfg: DemoConfig) -> None:
    """Register the demo's machines and bind each the seed-a model (what an engineer does with
    ``PUT /api/v1/machines/{id}/model``), so their runs are diagnosed from the first one."""
    from datetime import UTC, datetime

    from service.store.machine_models import bind_model
    from service.store.writes import ensure_point

    with sf() as s:
        for name, _, _ in demo_machines()[: cfg.machines]:
            _, machine_id, _ = ensure_point(s, cfg.site, name, POINT)
            bind_model(s, machine_id, rig="seed-a", rig_toml=None, created_by="demo", baseline_runs=2,
                       comment="demo: the machines are built like the seed's rig A", now=datetime.now(UTC))
        s.commit()


def _start_diagnoser(cfg: DemoConfig, db_url: str, endpoint: str):
    """`polewatch diagnoser` as its own process: a diagnosis is ~30 s of CPU in numba code that holds
    the GIL, which in this process would stall the worker and the simulated agents."""
    import subprocess
    import sys

    log_file = open(cfg.var_dir / "diagnoser.log", "wb")
    cmd = [sys.executable, "-m", "polewatch.cli", "diagnoser", "--db", db_url, "--mode", "client", "--connect", endpoint,
           "--pool", "1", "--poll-s", "1", "--lease-s", "120", "--log-level", "info"]
    try:
        return subprocess.Popen(cmd, stdout=log_file, stderr=subprocess.STDOUT)
    finally:
        log_file.close()


def _stop_diagnoser(proc, sf, drain_s: float) -> None:
    """Wait up to ``drain_s`` for the queued diagnoses, then SIGTERM (a job in hand finishes or its
    lease runs out: it is taken again at the next start)."""
    from sqlalchemy import func, select

    from service.store import models

    deadline = time.monotonic() + drain_s
    while time.monotonic() < deadline and proc.poll() is None:
        with sf() as s:
            left = s.scalar(select(func.count()).select_from(models.DiagnosisJob)
                            .where(models.DiagnosisJob.state.in_(("queued", "running"))))
        if not left:
            break
        time.sleep(1.0)
    proc.terminate()
    try:
        proc.wait(60)
    except Exception:  # noqa: BLE001 (it would not stop: kill it)
        proc.kill()
        proc.wait(10)


def _diagnoses(sf) -> tuple[dict, dict]:
    """{machine: ["<state> <rpm range>: <cause> (gain g)" per done run, oldest first]}, {job state: n}."""
    from sqlalchemy import func, select

    from service.store import models

    J, R, D, M = models.DiagnosisJob, models.Run, models.DiagnosisReport, models.Machine
    out: dict = {}
    with sf() as s:
        q = (select(M.name, R.state, R.rpm_min, R.rpm_max, J.state, D.cause, D.gain, J.error)
             .join(R, R.id == J.run_id).join(M, M.id == J.machine_id).outerjoin(D, D.id == J.report_id)
             .order_by(M.name, R.t_start_ns))
        for name, rstate, lo, hi, jstate, cause, gain, err in s.execute(q):
            what = f"{cause} (gain {gain:.2f})" if jstate == "done" else jstate + (f": {err[:60]}" if err else "")
            out.setdefault(name, []).append(f"{rstate} {lo:.0f}-{hi:.0f} rpm: {what}")
        states = dict(s.execute(select(J.state, func.count()).group_by(J.state)).all())
    return out, states


def _start_api(cfg: DemoConfig, db_url: str, endpoint: str, sf):
    import uvicorn

    from service.api.app import create_app
    from service.api.auth import create_token
    from service.api.settings import Settings

    with sf() as s:
        token = create_token(s, "admin", "demo")
        s.commit()
    # client mode: a peer hub does not broker between peers, so a peer API would see neither the
    # agents' liveliness tokens nor their window frames (dashboard live panel); a client is routed.
    app = create_app(Settings(db_url=db_url, zenoh_mode="client", zenoh_connect=[endpoint]))
    server = uvicorn.Server(uvicorn.Config(app, host=cfg.host, port=cfg.port, log_level="warning"))
    # the thread is joined at the end: a server still closing its Zenoh session at exit crashes the interpreter
    thread = threading.Thread(target=server.run, name="api", daemon=True)
    thread.start()
    deadline = time.monotonic() + 10
    while not server.started and time.monotonic() < deadline:
        time.sleep(0.05)
    if not server.started:
        raise RuntimeError(f"the API did not start on {cfg.host}:{cfg.port} (port in use?)")
    return server, thread, token


def _rotor(cfg: DemoConfig, faults: tuple, f_n: float, seed: int):
    """The simulated machine: startup 0 -> 7000 rpm in 140 s, hold 20 s, coastdown, rest 10 s, repeated."""
    if cfg.model == "jeffcott":
        from service.physics.jeffcott import Jeffcott, JeffcottStream, cycle_speed

        return JeffcottStream(Jeffcott(f_n=f_n), cfg.fs, speed=cycle_speed, seed=seed)
    from service.physics import RotorStream, SpeedProfile

    return RotorStream("seed-a", SpeedProfile.cycle(rpm_max=7000.0, ramp=140.0, hold=20.0, rest=10.0), cfg.fs,
                       faults=list(faults), seed=seed)


def _sim_agent(cfg: DemoConfig, machine: str, rotor, endpoint: str, stop: threading.Event, counters: dict) -> None:
    """One edge agent: simulated rotor -> keyphasor, capture, windows -> Zenoh, store-and-forward."""
    from edge.agent import Agent, AgentConfig
    from edge.buffer import Buffer
    from edge.sources.sim import SimSource
    from schemas.bus import open_session

    source = SimSource(cfg.fs, chunk=cfg.window // 2, fn=rotor.next)
    buffer = Buffer(cfg.var_dir / "edge" / f"{cfg.site}-{machine}.sqlite")
    zs = open_session("peer", connect=[endpoint])
    agent = Agent(source, zs, AgentConfig(site=cfg.site, machine=machine, point=POINT, size=cfg.window,
                                          rate=cfg.speedup, drain_timeout=20.0), buffer)
    try:
        counters["agent"] = agent
        agent.run(stop)
    finally:
        agent.close()
        buffer.close()
        zs.close()
