"""`polewatch edge` as a process: the simulator through a router to a stand-in worker; clear errors."""
from schemas.bus import free_tcp_port, open_session
from schemas.wire import TransientState
from tests.edge.conftest import Acker, wait_until
from tests.edge.procs import Proc, wait_for_log


def test_sim_agent_through_a_router(tmp_path):
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = Proc("router", ["router", "--listen", ep], tmp_path)
    edge = Proc("edge", ["edge", "--source", "sim", "--site", "s1", "--machine", "m1", "--duration", "8", "--run-seconds", "8",
                         "--rpm-max", "3000", "--rate", "0", "--connect", ep, "--buffer", str(tmp_path / "b.sqlite"),
                         "--seed", "1"], tmp_path)
    session = acker = None
    try:
        router.start()
        assert wait_for_log(router, "listening", 60), router.logs()
        session = open_session("client", connect=[ep])
        acker = Acker(session)
        edge.start()
        assert edge.wait(240) == 0, edge.logs()
        assert wait_until(lambda: len(acker.stored) == 8, 60.0), edge.logs()
    finally:
        edge.kill()
        if acker is not None:
            acker.close()
        if session is not None:
            session.close()
        router.kill()
    assert sorted(s for _, s in acker.stored) == list(range(8))
    late = [h for h, _ in acker.stored.values() if h.seq >= 4]
    assert all(h.state == TransientState.startup and h.channels == ["x", "y", "angle"] for h in late)
    assert late[-1].speed_rpm > 1000


def run_cli(*args):
    """In-process (the error paths fail before any session or signal handler is set up)."""
    from typer.testing import CliRunner

    from polewatch.cli import app

    r = CliRunner().invoke(app, ["edge", "--site", "s1", "--machine", "m1", *args], env={"COLUMNS": "300", "NO_COLOR": "1"})
    return r.exit_code, " ".join(r.output.replace("\u2502", " ").split())  # rich boxes and wrapping out


def test_bad_options_give_clear_errors(tmp_path):
    code, out = run_cli("--source", "replay")
    assert code == 2 and "--file" in out
    code, out = run_cli("--source", "replay", "--file", str(tmp_path / "nope.csv"))
    assert code == 2 and "does not exist" in out
    code, out = run_cli("--source", "tape")
    assert code == 2 and "sim or replay" in out
    code, out = run_cli("--source", "sim", "--site", "bad/site")
    assert code == 2 and "site name" in out
