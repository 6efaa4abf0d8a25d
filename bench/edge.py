"""Edge benchmark: how fast one agent publishes, and how long a window takes to be stored.

    .venv/bin/python bench/edge.py                  # defaults: 20000 windows, 10 s at 1000 windows/s
    .venv/bin/python bench/edge.py --windows 5000 --seconds 5
    .venv/bin/python bench/edge.py --quick          # smoke run: 300 windows, 2 s at 50 windows/s

Prints one JSON line:
  publish: windows/s of 512 samples x 2 channels (x, y; 4 KiB of float32) through the edge
           publisher (append to the SQLite store-and-forward buffer, encode, put with BLOCK) to a
           subscriber that acks every window, counted until the last one is received; batch 1 is
           one transaction per window, batch 16 the group commit of an agent replaying as fast as
           possible (16 windows per chunk); and, as a peer measured in the same run, bare
           ``zenoh`` puts of the same frame bytes (BLOCK, no buffer) -> ``publish_vs_bare_put`` is
           the cost of losslessness;
  pipeline: windows/s of the pure pipeline (keyphasor, windowing, quality, capture), no I/O;
  latency_at_R_per_s: edge-to-stored, put -> ack received, ms p50/p99/max, at R windows/s offered
           for ``--seconds`` s, against the real worker (``polewatch worker``, SQLite store,
           through ``polewatch router``) -- the worker acks after its transaction commits, so this
           is an upper bound of edge-to-stored by one loopback hop. Frames are the agent's real
           windows (x, y, angle). If the worker cannot keep up, ``achieved_rate`` and
           ``acked_fraction`` say so and the latency grows with the backlog.
Not part of the test suite.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import zenoh  # noqa: E402

from edge.buffer import Buffer  # noqa: E402
from edge.pipeline import Frontend  # noqa: E402
from edge.publisher import Publisher  # noqa: E402
from edge.sources.base import ArraySource  # noqa: E402
from schemas import keys  # noqa: E402
from schemas.bus import free_tcp_port, open_session  # noqa: E402
from schemas.wire import AckFrame, WindowHeader, encode_window  # noqa: E402

N = 512
FS = 512.0


def fields(i: int, channels=("x", "y"), units=("m", "m")) -> dict:
    return dict(t0_ns=1_800_000_000_000_000_000 + i * 10**9, fs=FS, n=N, channels=list(channels), units=list(units),
                speed_rpm=3000.0, state="steady", quality=[], run_id=None)


class AckingCounter:
    def __init__(self, session: zenoh.Session):
        self.n = 0
        self.done = threading.Event()
        self.target = None
        self._acks = {}
        self._session = session
        self._sub = session.declare_subscriber(keys.ALL_WINDOWS, self._on)

    def _on(self, sample):
        self.n += 1
        key = str(sample.key_expr)
        if key.endswith("/win"):
            # the seq is in the header; only the publisher bench needs acks, and it needs them to drain
            from schemas.epoch import frame_digest
            from schemas.wire import decode_window

            frame = sample.payload.to_bytes()
            h, _ = decode_window(frame)
            ak = keys.ack_key(h.site, h.machine, h.point)
            pub = self._acks.get(ak) or self._acks.setdefault(ak, self._session.declare_publisher(ak))
            pub.put(AckFrame(point=h.point, seqs=[h.seq], epoch=h.epoch, digests=[frame_digest(frame)]).model_dump_json())  # #18
        if self.target is not None and self.n >= self.target:
            self.done.set()

    def close(self):
        self._sub.undeclare()


def bench_publish(windows: int, tmp: Path, batches=(1, 16)) -> dict:
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    a = open_session("peer", listen=[ep])
    b = open_session("peer", connect=[ep])
    try:
        counter = AckingCounter(b)
        time.sleep(0.5)
        rng = np.random.default_rng(0)
        samples = (1e-5 * rng.standard_normal((2, N))).astype(np.float32)
        rates = {}
        received = 0
        for batch in batches:
            buf = Buffer(tmp / f"bench-buffer-{batch}.sqlite")
            pub = Publisher(a, "bench", f"m{batch}", buf)
            counter.n, counter.target = 0, windows
            counter.done.clear()
            t0 = time.perf_counter()
            for i in range(0, windows, batch):
                pub.publish_many("p1", [(fields(j), samples) for j in range(i, min(i + batch, windows))])
                if i % 1024 < batch:
                    pub.flush_acks()  # what the agent's tick does every 0.1 s
            counter.done.wait(120)
            rates[batch] = counter.n / (time.perf_counter() - t0)
            received = counter.n
            pub.close()
            buf.close()
        # bare puts of the same frames, same sessions, same subscriber (it decodes and acks too)
        frame = encode_window(WindowHeader(site="bench", machine="m1", point="p2", seq=0, **fields(0)), samples)
        raw = a.declare_publisher(keys.window_key("bench", "m1", "p2"), congestion_control=zenoh.CongestionControl.BLOCK)
        counter.n, counter.target = 0, windows
        counter.done.clear()
        t0 = time.perf_counter()
        for _ in range(windows):
            raw.put(frame)
        counter.done.wait(120)
        t_raw = time.perf_counter() - t0
        raw.undeclare()
        counter.close()
        bare = counter.n / t_raw
        return {"windows": windows, "received": received, "frame_bytes": len(frame),
                **{f"publish_windows_per_s_batch{k}": round(v) for k, v in rates.items()},
                "bare_put_windows_per_s": round(bare),
                **{f"publish_vs_bare_put_batch{k}": round(v / bare, 3) for k, v in rates.items()}}
    finally:
        b.close()
        a.close()


def bench_pipeline(seconds: float = 60.0) -> dict:
    t = np.arange(int(seconds * FS)) / FS
    rpm = 3000.0 * t / seconds
    phi = np.concatenate(([0.0], np.cumsum(rpm[:-1] * 2 * np.pi / 60) / FS))
    key = np.concatenate(([0.0], (np.diff(np.floor(phi / (2 * np.pi))) > 0).astype(float)))
    x, y = 1e-3 + 2e-5 * np.cos(phi), 1e-3 + 2e-5 * np.sin(phi)
    src = ArraySource(FS, x, y, key, chunk=512)
    fe = Frontend(FS, machine="m1")
    t0 = time.perf_counter()
    n = 0
    for c in src.chunks():
        n += len(fe.feed(c))
    n += len(fe.flush())
    return {"pipeline_windows_per_s": round(n / (time.perf_counter() - t0))}


def _proc(args: list[str], log: Path) -> subprocess.Popen:
    with open(log, "wb") as fh:
        return subprocess.Popen([sys.executable, "-m", "polewatch.cli", *args], cwd=ROOT, stdout=fh, stderr=subprocess.STDOUT,
                                env=dict(os.environ, PYTHONUNBUFFERED="1"))


def _wait_log(log: Path, text: str, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if log.exists() and text in log.read_text(errors="replace"):
            return True
        time.sleep(0.1)
    return False


def bench_latency(rate: float, seconds: float, tmp: Path) -> dict:
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    procs = []
    try:
        procs.append(_proc(["router", "--listen", ep], tmp / "router.log"))
        if not _wait_log(tmp / "router.log", "listening", 30):
            return {"error": "router did not start"}
        procs.append(_proc(["worker", "--connect", ep, "--db", f"sqlite:///{tmp / 'bench.db'}", "--register", "auto"],
                           tmp / "worker.log"))
        if not _wait_log(tmp / "worker.log", "worker serving", 120):
            return {"error": "worker did not start: " + (tmp / "worker.log").read_text()[-500:]}
        s = open_session("client", connect=[ep])
        try:
            time.sleep(1.0)
            buf = Buffer(tmp / "lat-buffer.sqlite")
            pub = Publisher(s, "bench", "lat", buf, ack_timeout=3600)  # no replays: measure first-send latency
            # real agent windows: a 3000 rpm steady run through the pipeline
            total = int(rate * seconds)
            tt = np.arange((total + 5) * N) / FS
            phi = 2 * np.pi * 50.0 * tt
            key = np.concatenate(([0.0], (np.diff(np.floor(phi / (2 * np.pi))) > 0).astype(float)))
            rng = np.random.default_rng(1)
            x = 1e-3 + 2e-5 * np.cos(phi) + 1e-6 * rng.standard_normal(len(tt))
            y = 1e-3 + 2e-5 * np.sin(phi) + 1e-6 * rng.standard_normal(len(tt))
            fe = Frontend(FS, machine="lat")
            drafts = []
            for c in ArraySource(FS, x, y, key, chunk=4096).chunks():
                drafts += fe.feed(c)
            drafts += fe.flush()
            warm, drafts = drafts[:5], drafts[5 : 5 + total]
            # warm-up: the worker compiles its numba kernels on the first window (tens of seconds on
            # a loaded machine when the cache is cold); that is start-up, not latency
            pub.publish_many("p1", [(d.wire_fields(), d.samples) for d in warm])
            deadline = time.monotonic() + 300
            while pub.stats.acked < len(warm) and time.monotonic() < deadline:
                pub.flush_acks()
                time.sleep(0.05)
            if pub.stats.acked < len(warm):
                return {"error": "worker did not acknowledge the warm-up windows in 300 s"}
            pub.latencies.clear()
            pub.stats.acked = 0
            t0 = time.perf_counter()
            for i, d in enumerate(drafts):
                delay = t0 + i / rate - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
                pub.publish("p1", d.wire_fields(), d.samples)
            t_send = time.perf_counter() - t0
            deadline = time.monotonic() + max(30.0, seconds * 3)
            while pub.stats.acked < len(drafts) and time.monotonic() < deadline:
                pub.flush_acks()
                time.sleep(0.05)
            lat = np.array(pub.latencies) * 1e3
            out = {"offered_rate": rate, "achieved_rate": round(len(drafts) / t_send), "windows": len(drafts),
                   "acked_fraction": round(pub.stats.acked / len(drafts), 4)}
            if len(lat):
                out.update(p50_ms=round(float(np.percentile(lat, 50)), 2), p99_ms=round(float(np.percentile(lat, 99)), 2),
                           max_ms=round(float(lat.max()), 2))
            stats = [line for line in (tmp / "worker.log").read_text(errors="replace").splitlines() if "stats" in line]
            if stats:  # the worker's own count, to tell a slow worker from lost acks
                out["worker_stats"] = stats[-1].split("stats ", 1)[-1]
            pub.close()
            buf.close()
            return out
        finally:
            s.close()
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--windows", type=int, default=20000, help="windows for the publish rate")
    ap.add_argument("--rate", type=float, action="append",
                    help="offered windows/s for a latency run (repeatable; default 1000 and 50)")
    ap.add_argument("--seconds", type=float, default=10.0, help="length of the latency run [s]")
    ap.add_argument("--quick", action="store_true", help="smoke run: 300 windows, one 2 s latency run at 50/s, 10 s pipeline")
    args = ap.parse_args()
    if args.quick:
        args.windows, args.seconds, args.rate = 300, 2.0, [50.0]
    with tempfile.TemporaryDirectory(prefix="pw-bench-edge-") as tmp:
        tmp = Path(tmp)
        out = {"bench": "edge", "cpus": os.cpu_count()}
        out["publish"] = bench_publish(args.windows, tmp)
        out["pipeline"] = bench_pipeline(10.0 if args.quick else 60.0)
        for rate in args.rate or [1000.0, 50.0]:
            run = tmp / f"lat-{rate:g}"
            run.mkdir()
            out[f"latency_at_{rate:g}_per_s"] = bench_latency(rate, args.seconds, run)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
