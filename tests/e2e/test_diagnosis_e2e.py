"""Acceptance (#16), end to end over real Zenoh on loopback, on SQLite and PostgreSQL: an edge publishes
two simulated startups, one with a hidden support anisotropy and one healthy; the worker stores and
archives them, the diagnoser closes, queues and diagnoses each run, and the cause appears on REST
(runs, report, fleet), on the SSE diagnosis stream, on Zenoh and on OPC UA; the anisotropy raises a
`diagnosis` advisory naming it, the healthy machine is diagnosed `none` and raises nothing.

The startups come from the hidden-effect generator (tests/e2e/hiddenruns.py): 60 s run-ups, the
length the fast hidden-effect tests of tests/diagnosis use (a shorter one does not name the cause
reliably); the two diagnoses run in parallel (pool 2), ~30 s each on an idle machine.
That generator is the reduced model the diagnosis' candidates fit: this test checks the service's
path (archive, queue, report, publication), not that the diagnosis holds on real machines; on the
demo's FE rotor a support anisotropy is not named (docs/diagnosis-service.md).
"""
from __future__ import annotations

import asyncio
import json
import threading

import httpx
import pytest
import zenoh
from sqlalchemy import func, select

from schemas import keys
from schemas.bus import free_tcp_port, open_session
from schemas.wire import WindowHeader, encode_window
from service.api.auth import create_token
from service.api.settings import Settings
from service.ident import IdentConfig
from service.jobs.runner import Diagnoser, DiagnoserConfig
from service.store import models as m
from service.store.partitions import forget_partitions
from service.worker import BatchedSink, Worker
from tests.api.live import serve, sse_messages
from tests.e2e.hiddenruns import drafts
from tests.helpers.store import Session, db_url, engine  # noqa: F401 (both databases)
from tests.helpers.wait import wait_until
from tests.scada.opcclient import client, read_last_diagnosis, running_gateway

pytestmark = pytest.mark.timeout(900)

T0 = 1_800_000_000_000_000_000  # 2027-01-15T08:00:00Z [ns]: in the future, so no run closes by silence
SITE, POINT = "plant", "de"
MACHINES = {"pump-7": (102, "support_anisotropy"), "fan-7": (101, "none")}  # hidden cause per machine
DURATION_S = 60.0


def _publish(edge, machine: str, seed: int, cause: str) -> int:
    pub = edge.declare_publisher(keys.window_key(SITE, machine, POINT), congestion_control=zenoh.CongestionControl.BLOCK)
    assert wait_until(lambda: pub.matching_status.matching, 60), "the worker's window subscription never arrived"
    ds = drafts(seed, cause, DURATION_S, machine=machine, start_ns=T0)
    for seq, d in enumerate(ds):
        pub.put(encode_window(WindowHeader(**d.header_fields(SITE, machine, POINT, seq)), d.samples.astype("<f4")))
    pub.undeclare()
    return len(ds)


class _Sse(threading.Thread):
    """Reads GET /stream/diagnoses from the beginning (last_event_id=0) into ``got``."""

    def __init__(self, base: str, ticket: str) -> None:
        super().__init__(daemon=True)
        self.base, self.ticket, self.got, self.error = base, ticket, [], None

    def run(self) -> None:
        try:
            with httpx.Client(base_url=self.base, timeout=httpx.Timeout(10, read=None)) as http:
                with http.stream("GET", "/api/v1/stream/diagnoses", params={"ticket": self.ticket,
                                                                            "last_event_id": 0}) as r:
                    for msg in sse_messages(r):
                        if msg.event == "diagnosis":
                            self.got.append((int(msg.id), msg.json()))
        except httpx.HTTPError as exc:  # the server stopping at the end of the test ends the stream
            self.error = exc


def test_hidden_fault_is_named_on_rest_sse_zenoh_and_opcua_and_a_healthy_run_gives_none(db_url, Session, tmp_path):  # noqa: F811
    forget_partitions()
    with Session() as s:
        viewer = create_token(s, "viewer", "scada")
    port = free_tcp_port()
    hub = open_session("peer", listen=[f"tcp/127.0.0.1:{port}"])  # worker, diagnoser
    edge = open_session("peer", connect=[f"tcp/127.0.0.1:{port}"])  # the edge agents, a Zenoh listener
    heard: list[dict] = []
    sub = edge.declare_subscriber(keys.ALL_DIAGNOSES, lambda smp: heard.append(json.loads(smp.payload.to_bytes())))
    worker = Worker(hub, BatchedSink(Session), ident=IdentConfig(order=2, harmonics=2, forgetting=0.998)).start()
    diagnoser = Diagnoser(Session, DiagnoserConfig(pool=2, poll_s=0.2, default_rig="seed-a"), bus=hub)
    try:
        with serve(Settings(db_url=db_url, presence=False, stream_poll_s=0.2)) as (base, _app), \
                running_gateway(Session, tmp_path) as (_gw, endpoint, certs), \
                httpx.Client(base_url=base, headers={"Authorization": f"Bearer {viewer}"}, timeout=30) as api:
            sse = _Sse(base, api.post("/api/v1/stream/tickets").json()["ticket"])
            sse.start()
            diagnoser.start()
            sent = sum(_publish(edge, name, seed, cause) for name, (seed, cause) in MACHINES.items())
            assert wait_until(lambda: worker.stats.stored >= sent, 120), worker.stats
            # both diagnoses arrive on the stream (each ~30 s; the timeout is a hang guard)
            assert wait_until(lambda: len(sse.got) >= 2, 600, step=0.5), (sse.got, sse.error, diagnoser.stats)

            machines = {i["name"]: i["id"] for i in api.get("/api/v1/machines").json()["items"]}
            by_machine = {d["machine"]: (i, d) for i, d in sse.got}
            assert sorted(by_machine) == sorted(MACHINES) and len(sse.got) == 2, sse.got
            for name, (_seed, cause) in MACHINES.items():
                mid = machines[name]
                report_id, event = by_machine[name]
                assert event["cause"] == cause and event["id"] == report_id and event["site"] == SITE
                # REST: the run (archived: every one of its windows has its samples), its status, its report
                runs = api.get(f"/api/v1/machines/{mid}/runs").json()["items"]
                startups = [r for r in runs if r["state"] == "startup"]
                assert len(startups) == 1, runs
                run = startups[0]
                assert run["closed"] and run["rpm_max"] > 6000 and run["id"] == event["run_id"]
                assert run["diagnosis"]["status"] == "done" and run["diagnosis"]["cause"] == cause
                assert run["diagnosis"]["report_id"] == report_id
                with Session() as s:
                    n = s.scalar(select(func.count()).select_from(m.Window).where(m.Window.run_id == run["id"]))
                assert run["n_windows"] == n > 40, (run, n)
                body = api.get(f"/api/v1/runs/{run['id']}/diagnosis").json()
                assert body["cause"] == cause and body["job"]["run_id"] == run["id"]
                assert body["gain"] == pytest.approx(event["gain"]) and body["curves"]["speed_rpm"]
                assert [r["machine"] for r in api.get("/api/v1/fleet/diagnoses",
                                                      params={"cause": cause}).json()["items"]] == [name]
                # alarms: the named cause raises a diagnosis advisory naming it, `none` raises nothing
                active = [a for a in api.get("/api/v1/alarms/active").json()["items"] if a["machine_id"] == mid]
                assert [(a["kind"], a["class_name"]) for a in active] == ([] if cause == "none" else
                                                                          [("diagnosis", cause)]), active
            # Zenoh: the diagnoser published each (best effort, but on loopback it arrives)
            assert wait_until(lambda: len(heard) >= 2, 10)
            assert sorted((h["machine"], h["cause"]) for h in heard) == sorted((n, c) for n, (_s, c) in MACHINES.items())

            # OPC UA: the LastDiagnosis nodes of both machines, as a SCADA client reads them
            async def read_opcua() -> dict:
                async with await client(endpoint, certs, "scada", viewer) as c:
                    out = {}
                    for name in MACHINES:
                        for _ in range(100):  # the gateway polls every 0.1 s
                            got = await read_last_diagnosis(c, SITE, name)
                            if got["RunId"]:
                                break
                            await asyncio.sleep(0.1)
                        out[name] = got
                    return out

            opc = asyncio.run(read_opcua())
            for name, (_seed, cause) in MACHINES.items():
                _rid, event = by_machine[name]
                assert opc[name]["Cause"] == cause and opc[name]["RunId"] == event["run_id"]
                assert opc[name]["Gain"] == pytest.approx(event["gain"])
    finally:
        diagnoser.stop()
        worker.stop()
        sub.undeclare()
        edge.close()
        hub.close()
    with Session() as s:  # each run diagnosed exactly once
        assert s.scalar(select(func.count()).select_from(m.DiagnosisReport)) == 2
