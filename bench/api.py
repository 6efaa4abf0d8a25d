"""API benchmark: how fast agent presence and live alarms reach a client of the HTTP API.

    .venv/bin/python bench/api.py                 # 20 repeats
    .venv/bin/python bench/api.py --repeats 50

Prints one JSON line:
  presence: an edge agent (its own Zenoh session) declares its liveliness token, later closes its
            session as a killed agent would; ``api_*_ms`` is until ``GET /api/v1/agents`` (polled as
            fast as it answers) shows the change, ``zenoh_*_ms`` until a bare liveliness subscriber
            in a third session sees it -- the peer measured in the same run; ``*_ratio`` = api/zenoh.
            Requirement: appear/disappear within 2000 ms.
  alarm:    a new event row is committed to the database by another writer and announced on
            ``pw/<site>/<machine>/alarms``; ``sse_ms`` is until the SSE client receives it (poll
            period set to 60 s, so only the Zenoh wake-up can deliver it early), ``zenoh_ms`` until
            a bare subscriber of the alarm key sees the announcement; ``sse_ratio`` = sse/zenoh.
p50 and max over the repeats, in ms.

    .venv/bin/python bench/api.py --fleet DB_URL  # on a database loaded by bench/store.py --keep

prints the REST read endpoints' latency instead (``fleet``: p50/p95 wall in ms over ``--repeats``
requests through the ASGI app in-process, no network): ``/fleet/aggregates`` over the last 1 h,
24 h and 7 d of the bench data, the first 1000-row pages of ``/fleet/poles`` (last hour) and of
``/machines/{id}/poles`` (7 days, mode 1). It only calls the HTTP API, so the same script times
any version of the code. Not part of the test suite.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import httpx  # noqa: E402
import zenoh  # noqa: E402

from schemas import keys  # noqa: E402
from schemas.bus import free_tcp_port, open_session  # noqa: E402
from service.api.auth import create_token  # noqa: E402
from service.api.settings import Settings  # noqa: E402
from service.store.db import init_db, make_engine, session_factory  # noqa: E402
from tests.api.conftest import DAMPING_RULE, feed  # noqa: E402
from tests.api.live import serve, sse_messages  # noqa: E402


def _until(pred, timeout=10.0) -> float:
    t0 = time.perf_counter()
    while not pred():
        if time.perf_counter() - t0 > timeout:
            raise TimeoutError("no change within 10 s")
    return time.perf_counter()


def _stats(xs: list[float]) -> dict:
    return {"p50": round(statistics.median(xs), 2), "max": round(max(xs), 2)}


def bench(repeats: int) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="pw-bench-api-"))
    url = f"sqlite:///{tmp / 'pw.db'}"
    engine = make_engine(url)
    init_db(engine)
    sessions = session_factory(engine)
    with sessions() as s:
        viewer = create_token(s, "viewer", "bench-viewer")
    feed(sessions, 0, 0.05)
    from schemas.alarms import AlarmRuleIn
    from service.alarms import store as alarm_store

    with sessions() as s:
        alarm_store.create_rule(s, AlarmRuleIn.model_validate(DAMPING_RULE))
        s.commit()
    port = free_tcp_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    out: dict = {"repeats": repeats}
    with serve(Settings(db_url=url, zenoh_listen=[endpoint], stream_poll_s=60)) as (base, _app):
        # Peers do not route for each other (gossip off): agent and writer connect to both.
        observer_ep = f"tcp/127.0.0.1:{free_tcp_port()}"
        observer = open_session("peer", listen=[observer_ep])
        both = [endpoint, observer_ep]
        seen: dict[str, float] = {}
        lv = observer.liveliness().declare_subscriber(
            "pw/*/*/@alive",
            lambda s: seen.__setitem__("put" if s.kind == zenoh.SampleKind.PUT else "delete", time.perf_counter()))
        alarm_seen: list[float] = []
        asub = observer.declare_subscriber(keys.ALL_ALARMS, lambda s: alarm_seen.append(time.perf_counter()))
        h = {"Authorization": f"Bearer {viewer}"}
        with httpx.Client(base_url=base, headers=h, timeout=20) as http:

            last: dict = {}

            def present() -> bool:
                items = http.get("/api/v1/agents").json()["items"]
                last["items"] = items
                return any(a["present"] for a in items)

            api_up, api_down, z_up, z_down, cb_up = [], [], [], [], []
            for _ in range(repeats):
                agent = open_session("peer", connect=both)
                time.sleep(0.3)  # the agent's session is connected; measure the token alone
                seen.clear()
                t0, wall0 = time.perf_counter(), datetime.now(UTC)
                token = agent.liveliness().declare_token(keys.alive_key("plant", "pump1"))
                api_up.append((_until(present) - t0) * 1e3)
                since = datetime.fromisoformat(last["items"][0]["since"])
                cb_up.append((since - wall0).total_seconds() * 1e3)
                _until(lambda: "put" in seen)
                z_up.append((seen["put"] - t0) * 1e3)
                t0 = time.perf_counter()
                agent.close()
                api_down.append((_until(lambda: not present()) - t0) * 1e3)
                _until(lambda: "delete" in seen)
                z_down.append((seen["delete"] - t0) * 1e3)
                del token
            out["presence"] = {
                "api_appear_ms": _stats(api_up), "api_session_appear_ms": _stats(cb_up), "zenoh_appear_ms": _stats(z_up),
                "api_disappear_ms": _stats(api_down), "zenoh_disappear_ms": _stats(z_down),
                "appear_ratio": round(statistics.median(api_up) / statistics.median(z_up), 2),
                "disappear_ratio": round(statistics.median(api_down) / statistics.median(z_down), 2),
            }

            writer = open_session("peer", connect=both)
            time.sleep(0.5)
            sse_ms, z_ms = [], []
            with http.stream("GET", "/api/v1/stream/alarms") as r:
                msgs = sse_messages(r)
                next(m for m in msgs if m.comment and m.comment.startswith("polewatch alarm stream"))
                for seq in range(1, repeats + 1):
                    events = feed(sessions, seq, 0.02 if seq % 2 else 0.05)  # committed by "another process"
                    alarm_seen.clear()
                    t0 = time.perf_counter()
                    writer.put(keys.alarms_key("plant", "pump1"), events[0].model_dump_json())
                    got = next(m for m in msgs if m.event == "alarm")
                    sse_ms.append((time.perf_counter() - t0) * 1e3)
                    assert int(got.id) == events[0].id
                    _until(lambda: bool(alarm_seen))
                    z_ms.append((alarm_seen[0] - t0) * 1e3)
            out["alarm"] = {"sse_ms": _stats(sse_ms), "zenoh_ms": _stats(z_ms),
                            "sse_ratio": round(statistics.median(sse_ms) / statistics.median(z_ms), 2)}
            writer.close()
        lv.undeclare()
        asub.undeclare()
        observer.close()
    engine.dispose()
    return out


def bench_fleet(url: str, repeats: int) -> dict:
    """The read endpoints on a bench/store.py database (data ends at 2027-01-15T08:00Z)."""
    from fastapi.testclient import TestClient

    from service.api.app import create_app

    engine = make_engine(url)
    with session_factory(engine)() as s:
        token = create_token(s, "viewer", f"bench-{time.time_ns()}")
    engine.dispose()
    end = datetime(2027, 1, 15, 8, 0, tzinfo=UTC)

    def ago(hours: float) -> str:
        return (end - timedelta(hours=hours)).isoformat()

    out: dict = {"repeats": repeats}
    with TestClient(create_app(Settings(db_url=url, presence=False))) as http:
        http.headers["Authorization"] = f"Bearer {token}"
        mid = http.get("/api/v1/machines", params={"site": "fleet"}).json()["items"][0]["id"]
        calls = {
            "fleet_aggregates_1h": ("/api/v1/fleet/aggregates", {"start": ago(1)}),
            "fleet_aggregates_24h": ("/api/v1/fleet/aggregates", {"start": ago(24)}),
            "fleet_aggregates_7d": ("/api/v1/fleet/aggregates", {"start": ago(24 * 7)}),
            "fleet_poles_1h_first_page": ("/api/v1/fleet/poles", {"start": ago(1), "limit": 1000}),
            "machine_poles_7d_first_page": (f"/api/v1/machines/{mid}/poles", {"start": ago(24 * 7), "mode": 1,
                                                                              "limit": 1000}),
        }
        for name, (path, params) in calls.items():
            r = http.get(path, params=params)  # warm the connection and plan cache
            times, failed = [], []
            for _ in range(repeats):
                t = time.perf_counter()
                code = http.get(path, params=params).status_code
                if code == 200:
                    times.append((time.perf_counter() - t) * 1e3)
                else:  # e.g. 503 when a long scan loses its connection on a loaded machine
                    failed.append(code)
            times.sort()
            out[name] = {"p50_ms": round(statistics.median(times), 1) if times else None,
                         "p95_ms": round(times[min(len(times) - 1, int(0.95 * len(times)))], 1) if times else None,
                         "items": len(r.json()["items"]) if r.status_code == 200 else None, "failed": failed}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--quick", action="store_true", help="smoke run: 2 repeats")
    ap.add_argument("--fleet", metavar="DB_URL", default=None,
                    help="time the REST read endpoints on a bench/store.py --keep database instead")
    args = ap.parse_args()
    repeats = 2 if args.quick else args.repeats
    if args.fleet:
        print(json.dumps({"fleet": bench_fleet(args.fleet, repeats)}))
    else:
        print(json.dumps(bench(repeats)))


if __name__ == "__main__":
    main()
