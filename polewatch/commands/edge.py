"""`polewatch edge`: run an edge agent (simulator or file replay) publishing windows over Zenoh.

Also the composition point for edge-side identification: :func:`make_identifier` builds the
``(header, samples) -> [PoleFrame]`` callable from ``service.ident`` (the ``edge`` package itself
never imports ``service`` beyond the simulator).
"""
from __future__ import annotations

import signal
import threading
import time
from pathlib import Path

import numpy as np
import typer

from polewatch import options
from polewatch.logs import setup_logging


def make_identifier(order: int | str = 2, harmonics: int = 2, forgetting: float = 0.99, reset_on_transient: bool = True):
    """An edge identifier ``(header, samples) -> [PoleFrame]``: :func:`service.ident.identify_frame`
    with its carry / reset rule (the RLS state continues across in-sequence windows of one run)."""
    from service.ident import IdentConfig, identify_frame

    config = IdentConfig(order=order, harmonics=harmonics, forgetting=forgetting, reset_on_transient=reset_on_transient)
    carries: dict = {}

    def identify(header, samples: np.ndarray) -> list:
        return identify_frame(header, samples, config, carries)

    return identify


def _range(text: str | None, scale: float, what: str) -> tuple[float, float] | None:
    if not text:
        return None
    try:
        lo, hi = (float(v) * scale for v in text.split(","))
    except ValueError:
        raise typer.BadParameter(f"{what} must be 'LOW,HIGH', not {text!r}") from None
    return lo, hi


def _chunk(window: int, rate: float) -> int:
    """Samples per source chunk: small when paced (latency), 16 windows as fast as possible
    (the buffer commits the windows of one chunk together)."""
    return 16 * window if rate <= 0 else max(window // 2, 64)


def open_session_retry(mode: str, listen: list[str], connect: list[str], timeout: float, config_file: Path | None = None):
    """Open the Zenoh session, retrying while the router is not up yet, for at most ``timeout`` s."""
    import zenoh

    from schemas.bus import open_session

    deadline = time.monotonic() + timeout
    while True:
        try:
            return open_session(mode, listen, connect, config_file)
        except zenoh.ZError as exc:  # no endpoint answers (yet)
            if time.monotonic() >= deadline:
                raise typer.BadParameter(f"cannot reach Zenoh at {', '.join(connect) or '(no endpoint)'}: {exc}") from None
            time.sleep(0.5)


def register(app: typer.Typer) -> None:
    @app.command("edge")
    def edge(
        source: str = typer.Option("sim", help="sim | replay"),
        site: str = typer.Option(..., help="site name (key chunk)"),
        machine: str = typer.Option(..., help="machine name (key chunk)"),
        point: str = typer.Option("p1", help="measurement point (probe pair) name"),
        file: Path = typer.Option(None, help="recording to replay (csv, npz, parquet, wav, tdms)"),
        format: str = typer.Option(None, "--format", help="file format if the suffix does not tell"),
        map: str = typer.Option(None, "--map", help="columns: 'x=COL,y=COL,key=COL[,t=COL]' (WAV: channel indexes)"),
        unit: str = typer.Option("m", help="unit of x and y in the file: m, mm, um, mil or V"),
        sensitivity: float = typer.Option(None, help="probe sensitivity [V/mm] for --unit V (default 7.87)"),
        fs: float = typer.Option(None, help="sampling frequency [Hz] if the file does not give it; sim: 512"),
        group: str = typer.Option(None, help="TDMS group (default: the first)"),
        wav_full_scale: float = typer.Option(1.0, help="value of WAV full scale in --unit"),
        duration: float = typer.Option(None, help="sim: seconds to simulate (default: forever)"),
        seed: int = typer.Option(None, help="sim: random seed"),
        run_seconds: float = typer.Option(140.0, help="sim: length of each startup / coastdown run [s]"),
        rpm_max: float = typer.Option(7000.0, help="sim: top speed of a run [rpm]"),
        rate: float = typer.Option(1.0, help="pace: 1 real time, 10 ten times faster, 0 as fast as possible"),
        window: int = typer.Option(512, help="samples per window"),
        hop: int = typer.Option(None, help="samples between window starts (default: the window size)"),
        key_high: float = typer.Option(None, help="keyphasor upper threshold (with --key-low; default automatic)"),
        key_low: float = typer.Option(None, help="keyphasor lower threshold"),
        key_polarity: int = typer.Option(1, help="-1 for a negative-going notch"),
        min_rpm: float = typer.Option(30.0, help="slowest speed with a keyphasor reference [rpm]"),
        stop_rpm: float = typer.Option(60.0, help="below this speed the machine is stopped [rpm]"),
        range_start: float = typer.Option(0.0, help="keep transient windows from this many s after the run start (seed: 10)"),
        range_end: float = typer.Option(None, help="... up to this many s after the run start (seed: 90)"),
        delta_rpm: float = typer.Option(0.0, help="transient trigger: keep a window every DELTA rpm (0: all)"),
        delta_t: float = typer.Option(0.0, help="steady/stopped trigger: keep a window every DELTA s (0: all)"),
        gap_range_um: str = typer.Option(None, help="probe gap (window mean) 'LOW,HIGH' [um]; outside -> not OK"),
        clip_level_um: float = typer.Option(None, help="|x|,|y| at or above this [um] -> clipping"),
        connect: list[str] = options.connect(),
        listen: list[str] = typer.Option([], help="Zenoh endpoints to listen on (peer mode)"),
        mode: str = typer.Option("client", help="Zenoh mode: client (through a router) or peer"),
        connect_timeout: float = typer.Option(30.0, help="wait this long for the router at start [s]"),
        zenoh_config: Path = typer.Option(None, help="Zenoh config file of a secured bus (TLS, auth; `polewatch certs`)"),
        buffer: Path = typer.Option(None, help="store-and-forward SQLite file (default var/edge/SITE-MACHINE-POINT.sqlite)"),
        buffer_mb: float = typer.Option(256.0, help="store-and-forward bound [MiB]; full -> oldest evicted, loudly"),
        ack_timeout: float = typer.Option(3.0, help="resend a window not acknowledged after this long [s]"),
        drain_timeout: float = typer.Option(30.0, help="at the end, wait this long for outstanding acks [s]"),
        identify: bool = typer.Option(False, "--identify", help="also identify poles at the edge and publish pw/.../poles"),
        poles_only: bool = typer.Option(False, "--poles-only", help="publish only poles (thin link); implies --identify"),
        order: int = typer.Option(2, help="edge identification: AR order"),
        harmonics: int = typer.Option(2, help="edge identification: ARX harmonics of running speed"),
        log_level: str = options.log_level(),
        metrics_port: int = typer.Option(0, "--metrics-port", min=0, max=65535,
                                         help="serve buffer metrics at http://127.0.0.1:PORT/metrics (0: off)"),
    ) -> None:
        """Acquire, window, and publish to pw/SITE/MACHINE/POINT/win with store-and-forward."""
        from edge.agent import Agent, AgentConfig
        from edge.buffer import Buffer
        from edge.capture import CaptureConfig
        from edge.sources.base import Source
        from edge.sources.replay import ChannelMap, ReplayError, ReplaySource
        from edge.sources.sim import SimSource
        from edge.windowing import QualityConfig

        setup_logging(log_level)
        src: Source
        try:
            if source == "sim":
                src = SimSource(fs or 512.0, duration=duration, chunk=_chunk(window, rate), seed=seed, run_seconds=run_seconds,
                                rpm_max=rpm_max)
            elif source == "replay":
                if file is None:
                    raise typer.BadParameter("--source replay needs --file")
                cmap = ChannelMap.parse(map, unit=unit, sensitivity_v_per_mm=sensitivity)
                src = ReplaySource(file, cmap, fmt=format, fs=fs, group=group, wav_full_scale=wav_full_scale,
                                   chunk=_chunk(window, rate))
            else:
                raise typer.BadParameter(f"--source must be sim or replay, not {source!r}")
            kp = {"min_rpm": min_rpm, "polarity": key_polarity}
            if key_high is not None or key_low is not None:
                kp.update(high=key_high, low=key_low)
            config = AgentConfig(
                site=site, machine=machine, point=point, size=window, hop=hop, rate=rate, keyphasor=kp,
                capture=CaptureConfig(stop_rpm=stop_rpm, range_start_s=range_start, range_end_s=range_end, delta_rpm=delta_rpm,
                                      delta_t_s=delta_t),
                quality=QualityConfig(gap_range=_range(gap_range_um, 1e-6, "--gap-range-um"),
                                      clip_level=None if clip_level_um is None else clip_level_um * 1e-6),
                ack_timeout=ack_timeout, drain_timeout=drain_timeout, poles_only=poles_only)
        except (ValueError, ReplayError) as exc:
            raise typer.BadParameter(str(exc)) from None
        path = buffer or Path("var/edge") / f"{site}-{machine}-{point}.sqlite"
        buf = Buffer(path, max_bytes=int(buffer_mb * 1024 * 1024))
        identifier = make_identifier(order=order, harmonics=harmonics) if (identify or poles_only) else None
        zs = open_session_retry(mode, listen, connect, connect_timeout, zenoh_config)
        stop = threading.Event()

        def on_signal(*_):
            stop.set()
            config.drain_timeout = min(config.drain_timeout, 2.0)

        signal.signal(signal.SIGTERM, on_signal)
        signal.signal(signal.SIGINT, on_signal)
        agent = Agent(src, zs, config, buf, identifier=identifier)
        if buf.frames:
            typer.echo(f"{buf.frames} unacknowledged window(s) from a previous run in {path}: replaying them", err=True)
        typer.echo(f"edge {site}/{machine}/{point}: {source} at {src.fs:g} Hz -> {', '.join(connect)} (buffer {path})", err=True)
        metrics = None
        if metrics_port:
            from edge.metrics import EdgeCollector, serve_metrics

            collector = EdgeCollector(buf, lambda: agent.publisher.stats, {"site": site, "machine": machine, "point": point})
            metrics, _ = serve_metrics(metrics_port, collector)
        try:
            res = agent.run(stop)
            typer.echo(f"done: {res}", err=True)
        finally:
            if metrics is not None:
                metrics.shutdown()
            agent.close()
            buf.close()
            zs.close()
