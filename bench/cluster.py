"""Cluster benchmark: how many machines x channels the multi-process deployment sustains.

    .venv/bin/python bench/cluster.py                                   # steps 25,50,100,200,400,1000 machines, 30 s each
    .venv/bin/python bench/cluster.py --machines 1000 --seconds 300     # the issue #9 target
    .venv/bin/python bench/cluster.py --machines 50,100 --seconds 20 --db postgresql+psycopg://postgres@127.0.0.1:5432/test
    .venv/bin/python bench/cluster.py --burst --machines 200            # every machine publishes at the same instant
    .venv/bin/python bench/cluster.py --path legacy --machines 10,25,50   # the per-window reference worker path
    .venv/bin/python bench/cluster.py --machines 200 --seconds 30 --tls both   # plain and TLS + mTLS + ACL, alternately
    .venv/bin/python bench/cluster.py --quick                           # smoke run: 2 machines, 5 s, SQLite
    .venv/bin/python bench/cluster.py --machines 1000 --seconds 60 --transients 20 --diagnoser   # issue #16
    .venv/bin/python bench/cluster.py --quick --transients 1 --diagnoser --ramp-s 30 --diagnosis-drain 240

``--tls on`` runs the bus secured as `polewatch certs` makes it (TLS with client certificates,
user/password, the router's deny-by-default ACL with this load generator allowed to publish every
machine's windows, i.e. one edge rule set per machine); ``--tls both`` runs each step plain, then
secured, then plain again, and reports the secured/plain ratios of p50/p99 latency and CPU.

Processes: a Zenoh router (`polewatch router`), two workers sharded by key expression
(`pw/site-a/**`, `pw/site-b/**`) on PostgreSQL (a fresh database per step), and this process as the
load: M machines x 2 channels (x, y) plus the shaft angle, one 512-sample window at 512 Hz per second
each (AR(2) response at 44 Hz), published with BLOCK, and a live subscriber on `pw/**/alarms`.
Every 5th window of a machine has a lightly damped pole (zeta 0.005) so a damping-floor rule
(alert 0.02) activates on it and clears on the next: window-to-alarm latency = time the alarm
event reaches the subscriber minus the time its window was published. With spread publication the
machines' fault windows are spread over the 5-second cycle too (machine i at seconds with
(sec + i) % 5 == 4); with ``--burst`` all machines' fault windows fall in the same second.

Publication is spread over the second by default: machine i publishes at phase i/M of every
second. A plant's edge agents are not phase-locked: each one's window clock starts when its agent
starts and drifts with its own crystal, so window completions are spread evenly over the second.
``--burst`` publishes all M windows at the start of each second instead (the worst case: a burst of
M windows, whose last alarms wait for the whole burst to be processed).

``--transients K`` (issue #16) makes K of the M machines (alternately of each site, spread over
the machine numbers) simulated rotors: each publishes, at 1 window/s like the others, the windows of
a real simulated run-up (``service.physics.simulate_run``, rig seed-a, 0 -> 7000 rpm in ``--ramp-s``
s, through ``edge.pipeline.Frontend`` as ``tests/jobs/simruns.py`` does: keyphasor angle channel,
states stopped -> startup (with a run_id) -> steady), precomputed once per process and replayed
with the machine's own seq, wall-clock t0 and run id. Before its run a transient machine repeats
the drafts' first window as stopped (no run id), after it its last (steady, top speed) window. The K runs end in
turn, evenly over the step (machine j's first steady window after its run at second
(j + 1/2) S / K of the S-second step), so runs close all through the step; since a run is longer
than a 60 s step, the whole load runs ``--preroll`` s before the measured step (default with
transients: the run's length; CPU, latency and lag count from the end of the pre-roll only). The
workers archive the run windows (kind transient, plus one steady window in 60 of every machine, out of phase)
and write 1X/2X order vectors of every window with an angle channel (all machines: the AR(2)
windows carry a 25 Hz angle too). The transient machines publish no fault windows, so the latency
is still that of the steady machines' damping-floor alarms. ``--diagnoser`` starts one
`polewatch diagnoser` (``--default-rig seed-a``: every closed run is diagnosed against seed-a, no
model rows needed; pool 1, poll 2 s) beside the workers, in a session of its own (as a supervisor
starts a service) at ``--diagnoser-nice`` (default 19: SCHED_IDLE, autogroup nice 19; see
``polewatch.priority``); its CPU is in ``cpu_cores.diagnoser``.
Per step: ``archive`` (rows by kind, order-vector rows, runs and closed runs, at the end of the
measured step and after the drain), ``diagnoses`` (jobs by state at the end of the step and
after the drain, the seconds of each diagnosis from the diagnoser's log). ``--diagnosis-drain S``
waits up to S s after the window drain for the queued diagnoses (default 0: the backlog is a
figure, not waited for).

Per step it prints the published and stored counts (stored after a drain of up to ``--drain`` s),
the worker lag (published - stored, sampled each second from the window id sequence high-water
mark, which is exact while no transaction rolls back: its growth over the step says whether the
workers keep up; lag_per_machine below 1 = less than one window behind), the alarm latency
p50/p99, how late the load generator ran behind its own schedule, and the CPU each part used
during the step (cores = CPU-seconds per wall second; this machine has os.cpu_count() cores):
router, each worker, the step database's PostgreSQL backends, all PostgreSQL processes (other
users of the server included), and this process (load generator + alarm subscriber, which share
the cores with everything else). One JSON line at the end:
  {"steps": [...], "sustained_machines": largest M with every window stored and lag not growing,
   "lag_grows_at": smallest M whose lag grew, "load_average": os.getloadavg() at the end}
Not part of the test suite.
"""
from __future__ import annotations

import argparse
import ast
import json
import os
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import zenoh  # noqa: E402

from schemas import keys  # noqa: E402
from schemas.alarms import AlarmRuleIn, RuleKind, RuleSpec  # noqa: E402
from schemas.bus import free_tcp_port, open_session  # noqa: E402
from schemas.wire import TransientState, WindowHeader, encode_window  # noqa: E402

FS, N = 512.0, 512
SITES = ("site-a", "site-b")


def ar2_windows(count: int, zeta: float, f: float = 44.0, seed: int = 0) -> np.ndarray:
    """``count`` windows (x, y, angle) of an AR(2) process with the given pole, float32."""
    rng = np.random.default_rng(seed)
    r = np.exp(-zeta * 2 * np.pi * f / FS)
    th = 2 * np.pi * f * np.sqrt(1 - zeta**2) / FS
    a1, a2 = 2 * r * np.cos(th), -r * r
    out = np.empty((count, 3, N), np.float32)
    for i in range(count):
        e = rng.standard_normal((2, N + 200)) * 1e-6
        y = np.zeros_like(e)
        for t in range(2, N + 200):
            y[:, t] = a1 * y[:, t - 1] + a2 * y[:, t - 2] + e[:, t]
        out[i, :2] = y[:, 200:]
        out[i, 2] = np.mod(np.arange(N) * 2 * np.pi * 25.0 / FS, 2 * np.pi)
    return out


_RUNS: dict[float, tuple] = {}


def startup_drafts(ramp_s: float, seed: int = 1) -> tuple:
    """The edge drafts of one simulated run-up of rig seed-a (0 -> 7000 rpm in ``ramp_s`` s, then 8 s at
    the top), as tests/jobs/simruns.py makes them; computed once per process (~11 s for 60 s)."""
    if ramp_s not in _RUNS:
        from edge.pipeline import Frontend
        from edge.sources.base import Chunk
        from service.physics import SpeedProfile, simulate_run

        prof = SpeedProfile((0.0, ramp_s), (0.0, 7000.0))
        rec = simulate_run(profile=prof, duration=ramp_s + 8.0, fs=FS, seed=seed)
        fe = Frontend(FS, machine="m", start_ns=0, size=N)
        out = []
        for i in range(0, rec.x.size, N):
            sl = slice(i, i + N)
            out += fe.feed(Chunk(np.asarray(rec.x[sl], float), np.asarray(rec.y[sl], float),
                                 np.asarray(rec.key[sl], float)))
        drafts = [d for d in out + fe.flush() if d.keep and d.samples.shape[1] == N]
        _RUNS[ramp_s] = tuple(drafts)
    return _RUNS[ramp_s]


def run_span(drafts) -> tuple[int, int]:
    """(index of the run's first window, index of the first window after it) in the drafts."""
    inside = [i for i, d in enumerate(drafts) if d.run_id]
    if not inside:
        raise ValueError("the simulated run-up has no run")
    return inside[0], inside[-1] + 1


def _iso(ns: int) -> str:
    from datetime import UTC, datetime

    return datetime.fromtimestamp(ns / 1e9, tz=UTC).strftime("%Y%m%dT%H%M%S.%fZ")


def transient_machines(machines: int, k: int) -> list[int]:
    """K machine indices, alternately of site-a (even) and site-b (odd), spread over the numbers."""
    k = min(k, machines)
    sides = [list(range(0, machines, 2)), list(range(1, machines, 2))]
    want = [(k + 1) // 2, k // 2]
    if want[1] > len(sides[1]):
        want = [k - len(sides[1]), len(sides[1])]
    picks = [[side[j * len(side) // n] for j in range(n)] if n else [] for side, n in zip(sides, want)]
    out = []
    for j in range(max(want)):
        out += [p[j] for p in picks if j < len(p)]
    return out


def archive_figures(engine) -> dict:
    with engine.connect() as c:
        kinds = {k: int(n) for k, n in c.execute(text("SELECT kind, COUNT(*) FROM window_samples GROUP BY kind"))}
        orders = int(c.scalar(text("SELECT COUNT(*) FROM window_orders")))
        runs = c.execute(text("SELECT COUNT(*), COALESCE(SUM(CASE WHEN closed THEN 1 ELSE 0 END), 0) FROM runs")).one()
    return {"archived_windows": sum(kinds.values()), "archived_by_kind": kinds, "order_rows": orders,
            "runs": int(runs[0]), "runs_closed": int(runs[1])}


def job_states(engine) -> dict:
    with engine.connect() as c:
        return {s: int(n) for s, n in c.execute(text("SELECT state, COUNT(*) FROM diagnosis_jobs GROUP BY state"))}


def fresh_database(server_url: str) -> str:
    url = make_url(server_url)
    name = f"pw_bench_{uuid.uuid4().hex[:8]}"
    admin = create_engine(url, isolation_level="AUTOCOMMIT")
    with admin.connect() as c:
        c.execute(text(f'CREATE DATABASE "{name}"'))
    admin.dispose()
    return url.set(database=name).render_as_string(hide_password=False)


def drop_database(db_url: str, server_url: str) -> None:
    name = make_url(db_url).database
    admin = create_engine(make_url(server_url), isolation_level="AUTOCOMMIT")
    with admin.connect() as c:
        c.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
    admin.dispose()


WORKER_PATH = "fast"  # --path: the workers' processing path (POLEWATCH_WORKER_PATH)
WORKER_ARGS: list[str] = []  # --batch-size etc., passed on to `polewatch worker`


def spawn(args: list[str], log: Path, *, own_session: bool = False) -> subprocess.Popen:
    # own_session: the process leads a session (its own autogroup), as a service supervisor starts it
    return subprocess.Popen([sys.executable, "-m", "polewatch.cli", *args], cwd=ROOT, stdout=open(log, "wb"),
                            stderr=subprocess.STDOUT, start_new_session=own_session,
                            env=dict(os.environ, PYTHONUNBUFFERED="1", POLEWATCH_WORKER_PATH=WORKER_PATH))


def wait_log(log: Path, text_: str, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if log.exists() and text_ in log.read_text(errors="replace"):
            return True
        time.sleep(0.1)
    return False


def stored_count(engine) -> int:
    with engine.connect() as c:
        return int(c.scalar(text("SELECT COUNT(*) FROM windows")))


def stored_high_water(engine) -> int:
    """Windows stored, from the id sequence's high-water mark (an index probe, not a count: cheap
    enough to sample every second of a long step; exact while no insert rolled back)."""
    with engine.connect() as c:
        return int(c.scalar(text("SELECT COALESCE(MAX(id), 0) FROM windows")))


_TICK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """User + system CPU time [s] of a process (0 if it is gone)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / _TICK
    except (OSError, IndexError, ValueError):
        return 0.0


def postgres_pids() -> list[int]:
    """Every PostgreSQL server process on this machine (backends and background workers)."""
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/comm") as fh:
                    if fh.read().strip() in ("postgres", "postmaster"):
                        out.append(int(d))
            except OSError:
                pass
    return out


def backend_pids(engine) -> list[int]:
    with engine.connect() as c:
        return [int(p) for p in c.scalars(text("SELECT pid FROM pg_stat_activity WHERE datname = current_database()"))]


def secure_bus(tmp: Path, names: list[tuple[str, str]]) -> dict[str, Path]:
    """PKI + Zenoh configs for the step: two workers, and the load generator as every machine's edge."""
    from polewatch.commands.certs import Identity, parse_worker, write_bus_files
    from schemas.bus import acl_rules

    pki = tmp / "pki"
    idents = [parse_worker(f"w-{site}=pw/{site}/**") for site in SITES] + [Identity("bench", "bench", "api")]
    write_bus_files(pki, idents, ["localhost"])
    conf_path = pki / "zenoh" / "router.json5"
    conf = json.loads(conf_path.read_text())
    acl = conf["access_control"]
    policy = next(p for p in acl["policies"] if p["id"] == "policy:bench")
    for site, m in names:
        for r in acl_rules("edge", site=site, machine=m):
            r["id"] = f"bench:{site}:{m}:{r['id']}"
            acl["rules"].append(r)
            policy["rules"].append(r["id"])
    conf_path.write_text(json.dumps(conf))
    return {"router": conf_path, **{f"w-{site}": pki / "zenoh" / f"worker-w-{site}.json5" for site in SITES},
            "bench": pki / "zenoh" / "bench.json5"}


def run_step(machines: int, seconds: float, server_url: str, tmp: Path, *, burst: bool = False, tls: bool = False,
             drain_s: float = 10.0, transients: int = 0, diagnoser: bool = False, ramp_s: float = 60.0,
             preroll: float | None = None, diagnosis_drain_s: float = 0.0,
             diagnoser_nice: int = 19) -> dict:
    from service.alarms import create_rule
    from service.store.db import init_db, make_engine, session_factory
    from service.store.repository import ensure_point

    sqlite = server_url.startswith("sqlite")  # --quick: one SQLite file in the step's directory
    db_url = f"sqlite:///{tmp / 'cluster.db'}" if sqlite else fresh_database(server_url)
    engine = make_engine(db_url)
    init_db(engine)
    names = [(SITES[i % 2], f"m{i:04d}") for i in range(machines)]
    with session_factory(engine)() as s:
        for site, m in names:
            ensure_point(s, site, m, "p1")
        create_rule(s, AlarmRuleIn(name="damping floor", spec=RuleSpec(kind=RuleKind.damping_floor, alert=0.02)))
        s.commit()

    port = free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    zconf: dict[str, Path] = {}
    if tls:
        zconf = secure_bus(tmp, names)
        ep = f"tls/localhost:{port}"

    def zopt(name: str) -> list[str]:
        return ["--zenoh-config", str(zconf[name])] if tls else []

    procs = {"router": spawn(["router", "--listen", ep.replace("localhost", "127.0.0.1"), *zopt("router")],
                             tmp / "router.log")}
    assert wait_log(tmp / "router.log", "listening", 30)
    for site in SITES:
        log = tmp / f"worker-{site}.log"
        procs[f"worker_{site}"] = spawn(["worker", "--mode", "client", "--connect", ep, "--db", db_url, "--keys",
                                         f"pw/{site}/**", "--register", "auto", "--register-rate", "1000",
                                         "--register-burst", "5000", *zopt(f"w-{site}"), *WORKER_ARGS], log)
    if diagnoser:
        procs["diagnoser"] = spawn(["diagnoser", "--mode", "client", "--connect", ep, "--db", db_url,
                                    "--default-rig", "seed-a", "--nice", str(diagnoser_nice), *zopt("bench")],
                                   tmp / "diagnoser.log", own_session=True)
    for site in SITES:
        assert wait_log(tmp / f"worker-{site}.log", "worker serving", 120), (tmp / f"worker-{site}.log").read_text()
    if diagnoser:
        assert wait_log(tmp / "diagnoser.log", ", pool ", 120), (tmp / "diagnoser.log").read_text()

    # --transients: K machines replay a simulated run-up (module docstring); machine -> (first global
    # second of its drafts, run id); the K runs end in turn over the measured step
    drafts = startup_drafts(ramp_s) if transients else ()
    first_run, after_run = run_span(drafts) if transients else (0, 0)
    pre = int(round(after_run if preroll is None else preroll)) if transients else int(round(preroll or 0))
    sim: dict[int, tuple[int, str]] = {}
    for j, i in enumerate(transient_machines(machines, transients) if transients else []):
        g0 = pre + int((j + 0.5) * seconds / transients) - after_run  # global second of its draft 0
        sim[i] = (g0, f"{names[i][1]}:startup:{_iso(0)}")  # run id set below (needs t_base)

    normal = ar2_windows(8, 0.05, seed=1)
    fault = ar2_windows(2, 0.005, seed=2)
    zs = open_session("client", connect=[ep], config_file=zconf.get("bench"))
    latencies: list[float] = []
    seen_at: list[float] = []  # monotonic arrival time of each latency sample
    last_fault_sent: dict[str, float] = {}  # machine -> publish time of its latest fault window

    def on_alarm(sample) -> None:
        ev = json.loads(sample.payload.to_bytes())
        # only fault windows activate the damping floor, and each is followed by a clearing one
        if measuring[0] and ev.get("event") == "activate" and ev["machine"] in last_fault_sent:
            latencies.append(time.time() - last_fault_sent[ev["machine"]])
            seen_at.append(time.monotonic())

    t_base = time.time_ns()
    sim = {i: (g0, f"{names[i][1]}:startup:{_iso(t_base + (g0 + first_run) * 1_000_000_000)}")
           for i, (g0, _) in sim.items()}
    measuring = [not pre]
    sub = zs.declare_subscriber(keys.ALL_ALARMS, on_alarm)
    pubs = {(site, m): zs.declare_publisher(keys.window_key(site, m, "p1"), congestion_control=zenoh.CongestionControl.BLOCK)
            for site, m in names}
    deadline = time.monotonic() + 60  # the workers' subscriptions have reached the router
    while not all(p.matching_status.matching for p in pubs.values()) and time.monotonic() < deadline:
        time.sleep(0.05)
    # phases: burst -> all at 0; spread -> machine i at i/M of the second, published in slots of
    # at most 10 ms (one sleep per slot, not per machine)
    slots = 1 if burst else max(1, min(machines, 100))
    slot_of = [0 if burst else i * slots // machines for i in range(machines)]
    by_slot: list[list[int]] = [[] for _ in range(slots)]
    for i, k in enumerate(slot_of):
        by_slot[k].append(i)
    # which of its windows is a fault: every 5th of each machine; spread: machine i's fault windows
    # are at seconds where (sec + i) % 5 == 4 (plants do not alarm in lockstep either), burst:
    # all machines' at the same seconds (the worst case: 2M alarm transitions in one second)
    phase5 = [0 if burst else i % 5 for i in range(machines)]
    published = published_before = 0
    lag_samples = []
    behind = []  # how late each slot's publication started against its schedule [s]
    backends: list[int] = []
    pg0: dict[int, float] = {}
    cpu0: dict[str, float] = {}
    self0 = os.times()
    start = time.monotonic() + pre  # the measured step starts after the pre-roll
    for sec in range(-pre, int(seconds)):
        if sec == 0:  # end of the pre-roll (or no pre-roll): measure from here
            backends = [] if sqlite else backend_pids(engine)
            cpu0 = {k: cpu_seconds(p.pid) for k, p in procs.items()}
            pg0 = {p: cpu_seconds(p) for p in postgres_pids()}
            self0 = os.times()
            measuring[0] = True
            published_before = published
        g = sec + pre  # global second: the windows' seq and time
        tick = start + sec
        for k, members in enumerate(by_slot):
            due = tick + k / slots
            pause = due - time.monotonic()
            if pause > 0:
                time.sleep(pause)
            behind.append(max(0.0, time.monotonic() - due))
            for i in members:
                site, m = names[i]
                t0 = t_base + g * 1_000_000_000
                if i in sim:  # a simulated rotor: its run-up's draft of this second
                    g0, run_id = sim[i]
                    d = drafts[min(max(g - g0, 0), len(drafts) - 1)]
                    f = d.header_fields(site, m, "p1", g)
                    f.update(t0_ns=t0, run_id=run_id if d.run_id else None)
                    if g < g0 + first_run:  # before its run: the machine stands still
                        f.update(state=TransientState.stopped, run_id=None)
                    pubs[(site, m)].put(encode_window(WindowHeader(**f), d.samples))
                    published += 1
                    continue
                is_fault = (g + phase5[i]) % 5 == 4
                data = fault[g % 2] if is_fault else normal[(g + i) % 8]
                h = WindowHeader(site=site, machine=m, point="p1", seq=g, t0_ns=t0, fs=FS,
                                 n=N, channels=["x", "y", "angle"], units=["m", "m", "rad"], speed_rpm=1500.0,
                                 state=TransientState.steady)
                frame = encode_window(h, data)
                if is_fault:
                    last_fault_sent[m] = time.time()
                pubs[(site, m)].put(frame)
                published += 1
        if sec >= 0:
            lag_samples.append(published - stored_high_water(engine))
    pause = start + int(seconds) - time.monotonic()
    if pause > 0:
        time.sleep(pause)
    offered_s = time.monotonic() - start
    self1 = os.times()
    cpu = {k: round((cpu_seconds(p.pid) - cpu0[k]) / offered_s, 3) for k, p in procs.items()}
    cpu["postgres_step_db"] = round(sum(cpu_seconds(p) - pg0.get(p, 0.0) for p in backends) / offered_s, 3)
    cpu["postgres_all"] = round(sum(cpu_seconds(p) - pg0.get(p, 0.0) for p in postgres_pids()) / offered_s, 3)
    cpu["bench_load_and_subscriber"] = round((self1.user + self1.system - self0.user - self0.system) / offered_s, 3)
    load = os.getloadavg()
    step_archive = archive_figures(engine)
    step_jobs = job_states(engine) if diagnoser else {}
    deadline = time.monotonic() + drain_s
    while stored_count(engine) < published and time.monotonic() < deadline:
        time.sleep(0.5)
    stored = stored_count(engine)
    deadline = time.monotonic() + (diagnosis_drain_s if diagnoser else 0.0)
    while time.monotonic() < deadline and {"queued", "running"} & set(job_states(engine)):
        time.sleep(1.0)
    drained_archive = archive_figures(engine)
    drained_jobs = job_states(engine) if diagnoser else {}
    sub.undeclare()
    for p in pubs.values():
        p.undeclare()
    zs.close()
    for p in procs.values():
        p.terminate()
    for p in procs.values():
        try:
            p.wait(20)
        except subprocess.TimeoutExpired:
            p.kill()
    engine.dispose()
    if not sqlite:
        drop_database(db_url, server_url)
    worker_stats = {}
    for site in SITES:  # the last stats line each worker logged (every 5 s): mean batch size
        lines = [ln for ln in (tmp / f"worker-{site}.log").read_text(errors="replace").splitlines() if " stats {" in ln]
        if lines:
            st = ast.literal_eval(lines[-1].split(" stats ", 1)[1])
            worker_stats[site] = {"received": st["received"], "batches": st.get("batches"), "failed": st["failed"],
                                  "mean_batch": round(st["received"] / st["batches"], 1) if st.get("batches") else None}
    diag_seconds = []
    if diagnoser:  # "run N diagnosed: cause (gain g) in X s"
        for ln in (tmp / "diagnoser.log").read_text(errors="replace").splitlines():
            if " diagnosed: " in ln and ln.rstrip().endswith(" s"):
                try:
                    diag_seconds.append(round(float(ln.rstrip()[:-2].rsplit(" in ", 1)[1]), 1))
                except (IndexError, ValueError):
                    pass
    half = max(1, len(lag_samples) // 2)
    lag_growth = float(np.mean(lag_samples[half:]) - np.mean(lag_samples[:half])) if len(lag_samples) > 1 else 0.0
    lat = np.array(latencies) * 1e3
    at = np.array(seen_at[:lat.size]) - start
    # p99 per 10 s of the step: a warm-up tail, or periodic stalls (checkpoints, vacuum, GC)?
    p99_10s = [round(float(np.percentile(lat[(at >= t) & (at < t + 10)], 99)), 1)
               for t in range(0, int(seconds), 10) if np.any((at >= t) & (at < t + 10))]
    return {
        "machines": machines, "channels": 2 * machines, "publication": "burst" if burst else "spread",
        "seconds": round(offered_s, 1),
        "windows_published": published, "windows_stored": stored, "not_stored_after_drain": published - stored,
        "offered_windows_per_s": round((published - published_before) / offered_s, 1),
        "lag_windows_first_half": float(np.mean(lag_samples[:half])),
        "lag_windows_second_half": float(np.mean(lag_samples[half:])),
        "lag_windows_max": int(max(lag_samples)) if lag_samples else 0,
        "lag_windows_first_10s": [int(v) for v in lag_samples[:10]],
        "lag_per_machine_p99": round(float(np.percentile(lag_samples, 99)) / machines, 3) if lag_samples else 0.0,
        "lag_growing": bool(lag_growth > machines),  # more than one window per machine behind, and rising
        "alarm_latency_ms_p50": round(float(np.percentile(lat, 50)), 1) if lat.size else None,
        "alarm_latency_ms_p99": round(float(np.percentile(lat, 99)), 1) if lat.size else None,
        "alarm_latency_ms_max": round(float(lat.max()), 1) if lat.size else None,
        "alarms_seen": int(lat.size),
        "alarm_latency_ms_p99_per_10s": p99_10s,
        "alarm_latency_ms_p99_after_10s": round(float(np.percentile(lat[at >= 10], 99)), 1) if np.any(at >= 10) else None,
        "generator_behind_ms_p99": round(float(np.percentile(behind, 99)) * 1e3, 1) if behind else 0.0,
        "cpu_cores": cpu, "cpu_count": os.cpu_count(), "workers": worker_stats,
        "load_average_1_5_15": [round(v, 2) for v in load],
        "transients": len(sim), "ramp_s": ramp_s if sim else None, "preroll_s": pre,
        "windows_published_in_step": published - published_before,
        "archive": {"step": step_archive, "after_drain": drained_archive},
        "diagnoser": diagnoser,
        "diagnoses": ({"step": step_jobs, "after_drain": drained_jobs, "done_in_step": step_jobs.get("done", 0),
                       "done_after_drain": drained_jobs.get("done", 0), "seconds_each": diag_seconds}
                      if diagnoser else None),
    }


TLS_RATIOS = {"alarm_latency_p50": ("alarm_latency_ms_p50",), "alarm_latency_p99": ("alarm_latency_ms_p99",),
              "router_cpu": ("cpu_cores", "router"), "worker_a_cpu": ("cpu_cores", "worker_site-a"),
              "worker_b_cpu": ("cpu_cores", "worker_site-b"), "load_generator_cpu": ("cpu_cores", "bench_load_and_subscriber")}


def tls_comparison(variants: list[dict]) -> dict:
    """Plain, TLS, plain of one step: the TLS run against the mean of the plain runs around it."""
    plain = [v for v in variants if not v["tls"]]
    secured = next(v for v in variants if v["tls"])

    def ratio(path: tuple[str, ...]) -> float | None:
        def get(v):
            for k in path:
                v = v.get(k) if isinstance(v, dict) else None
            return v if isinstance(v, (int, float)) else None
        base = [get(v) for v in plain]
        if None in base or get(secured) is None or not sum(base):
            return None
        return round(get(secured) / (sum(base) / len(base)), 3)

    out = dict(secured)
    out["plain_runs"] = plain
    out["tls_over_plain"] = {key: ratio(path) for key, path in TLS_RATIOS.items()}
    out["not_stored_after_drain"] = max(v["not_stored_after_drain"] for v in variants)
    out["lag_growing"] = any(v["lag_growing"] for v in variants)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--machines", default="25,50,100,200,400,1000", help="comma-separated steps")
    ap.add_argument("--seconds", type=float, default=30.0, help="length of each step [s]")
    ap.add_argument("--db", default=os.environ.get("POLEWATCH_TEST_PG_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/postgres"),
                    help="PostgreSQL server URL (a fresh database is created on it per step)")
    ap.add_argument("--stop-when-lagging", action=argparse.BooleanOptionalAction, default=True)
    ap.add_argument("--path", choices=("fast", "legacy"), default="fast",
                    help="worker processing path: fast (batched) or legacy (per window, the reference)")
    ap.add_argument("--burst", action="store_true",
                    help="all machines publish at the start of each second (default: spread over the second)")
    ap.add_argument("--tls", choices=("off", "on", "both"), default="off",
                    help="secured bus (TLS + mTLS + user/password + ACL); both: plain, TLS, plain per step")
    ap.add_argument("--drain", type=float, default=10.0, help="wait up to this long for the last windows [s]")
    ap.add_argument("--batch-size", type=int, default=None, help="passed to `polewatch worker`")
    ap.add_argument("--min-batch", type=int, default=None, help="passed to `polewatch worker`")
    ap.add_argument("--batch-ms", type=float, default=None, help="passed to `polewatch worker`")
    ap.add_argument("--stages", type=int, default=None, help="passed to `polewatch worker`")
    ap.add_argument("--linger-ms", type=float, default=None, help="passed to `polewatch worker`")
    ap.add_argument("--transients", type=int, default=0,
                    help="K machines publish a simulated run-up each, ending in turn over the step (issue #16)")
    ap.add_argument("--ramp-s", type=float, default=60.0, help="length of the simulated run-ups [s]")
    ap.add_argument("--preroll", type=float, default=None,
                    help="seconds of load before the measured step (default: the run's length with --transients, else 0)")
    ap.add_argument("--diagnoser-nice", type=int, default=19, choices=range(20), metavar="0-19",
                    help="the diagnoser's --nice (default 19: SCHED_IDLE in an autogroup of its own; 0: as the workers)")
    ap.add_argument("--diagnoser", action="store_true",
                    help="run one `polewatch diagnoser --default-rig seed-a` beside the workers (issue #16)")
    ap.add_argument("--diagnosis-drain", type=float, default=0.0,
                    help="after the window drain, wait up to this long for the queued diagnoses [s]")
    ap.add_argument("--quick", action="store_true",
                    help="smoke run: 2 machines for 5 s on SQLite (overrides --machines, --seconds, --db)")
    args = ap.parse_args()
    if args.quick:
        args.machines, args.seconds, args.db, args.drain = "2", 5.0, "sqlite", 30.0
    global WORKER_PATH
    WORKER_PATH = args.path
    for opt in ("batch_size", "min_batch", "batch_ms", "stages", "linger_ms"):
        if getattr(args, opt) is not None:
            WORKER_ARGS.extend([f"--{opt.replace('_', '-')}", str(getattr(args, opt))])
    if args.transients:
        startup_drafts(args.ramp_s)  # the simulation once, before any step's processes start
    steps = []
    for m in (int(v) for v in args.machines.split(",")):
        runs = {"off": [False], "on": [True], "both": [False, True, False]}[args.tls]
        variants = []
        for tls in runs:
            with tempfile.TemporaryDirectory(prefix="pw-bench-cluster-") as tmp:
                variant = run_step(m, args.seconds, args.db, Path(tmp), burst=args.burst, drain_s=args.drain, tls=tls,
                                   transients=args.transients, diagnoser=args.diagnoser, ramp_s=args.ramp_s,
                                   preroll=args.preroll, diagnosis_drain_s=args.diagnosis_drain,
                                   diagnoser_nice=args.diagnoser_nice)
            variant["tls"] = tls
            print(json.dumps(variant), file=sys.stderr)
            variants.append(variant)
        step = variants[0] if len(variants) == 1 else tls_comparison(variants)
        steps.append(step)
        if args.stop_when_lagging and (step["lag_growing"] or step["not_stored_after_drain"]):
            break
    ok = [s["machines"] for s in steps if not s["not_stored_after_drain"] and not s["lag_growing"]]
    bad = [s["machines"] for s in steps if s["not_stored_after_drain"] or s["lag_growing"]]
    print(json.dumps({"path": args.path, "publication": "burst" if args.burst else "spread", "worker_args": WORKER_ARGS,
                      "transients": args.transients, "diagnoser": args.diagnoser,
                      "diagnoser_nice": args.diagnoser_nice if args.diagnoser else None,
                      "steps": steps, "sustained_machines": max(ok) if ok else 0,
                      "lag_grows_at": min(bad) if bad else None,
                      "load_average_1_5_15": [round(v, 2) for v in os.getloadavg()],
                      "target": "1000 machines x 2 channels, 300 s, 0 lost, p99 < 250 ms"}))


if __name__ == "__main__":
    main()
