"""Zenoh transport security on real sessions (loopback): TLS + mTLS + user/password + router ACL.

The files come from ``polewatch certs`` (the same code the command runs). Each refusal is shown
beside an allowed message sent after it on the same session, so "nothing arrived" is told apart
from "not arrived yet": Zenoh delivers one session's messages to a subscriber in order.
"""
from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import pytest
import zenoh

from polewatch.commands.certs import Identity, parse_edge, parse_worker, write_bus_files
from schemas.bus import free_tcp_port, open_session

WAIT = 15.0


def _wait(cond, timeout: float = WAIT) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.02)
    return bool(cond())


@pytest.fixture(scope="module")
def pki(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("pki")
    idents = [parse_edge("site-a/m1"), parse_edge("site-a/m2"), parse_worker("wa=pw/site-a/**"),
              parse_worker("wb=pw/site-b/**"), Identity("api", "api", "api"),
              Identity("diagnoser", "diagnoser", "diagnoser")]
    write_bus_files(out, idents, ["localhost", "127.0.0.1"])
    return out


@pytest.fixture
def router(pki):
    port = free_tcp_port()
    zs = open_session("router", listen=[f"tls/127.0.0.1:{port}"], config_file=pki / "zenoh" / "router.json5")
    yield f"tls/localhost:{port}"
    zs.close()


@pytest.fixture
def client(pki, router):
    opened = []

    def _open(name: str, endpoint: str | None = None, config: Path | None = None):
        zs = open_session("client", connect=[endpoint or router], config_file=config or pki / "zenoh" / f"{name}.json5")
        opened.append(zs)
        return zs

    yield _open
    for zs in reversed(opened):
        zs.close()


def _collect(session, expr: str) -> list[tuple[str, bytes]]:
    got: list[tuple[str, bytes]] = []
    session.declare_subscriber(expr, lambda s: got.append((str(s.key_expr), s.payload.to_bytes())))
    return got


def _settle(publisher, key: str, got: list, marker: bytes = b"marker") -> None:
    """Publish ``marker`` on an allowed key until the subscriber sees it (declarations propagate)."""
    assert _wait(lambda: (publisher.put(key, marker), any(p == marker for _, p in got))[1], WAIT), got


def test_edge_publishes_its_own_windows_and_not_another_machines(client):
    worker = client("worker-wa")
    got = _collect(worker, "pw/site-a/**/win")
    edge = client("edge-site-a-m1")
    _settle(edge, "pw/site-a/m1/p1/win", got)
    got.clear()
    edge.put("pw/site-a/m2/p1/win", b"forged")  # another machine's key
    edge.put("pw/site-b/x/p1/win", b"forged")  # another site
    edge.put("pw/site-a/m1/p1/ack", b"forged")  # its own key space, but not a kind an edge publishes
    edge.put("pw/site-a/m1/alarms", b"forged")
    edge.put("pw/site-a/m1/p1/win", b"after")
    assert _wait(lambda: (("pw/site-a/m1/p1/win", b"after") in got))
    assert [p for _, p in got if p != b"marker"] == [b"after"], got


def test_edge_receives_only_its_own_acks(client):
    worker = client("worker-wa")
    m1, m2 = client("edge-site-a-m1"), client("edge-site-a-m2")
    own = _collect(m1, "pw/site-a/m1/*/ack")
    spied = _collect(m1, "pw/site-a/m2/*/ack")  # m1 asking for m2's acks
    wild = _collect(m1, "pw/**/ack")
    theirs = _collect(m2, "pw/site-a/m2/*/ack")
    _settle(worker, "pw/site-a/m2/p1/ack", theirs)
    _settle(worker, "pw/site-a/m1/p1/ack", own)
    worker.put("pw/site-a/m2/p1/ack", b"for m2")
    worker.put("pw/site-a/m1/p1/ack", b"for m1")
    assert _wait(lambda: ("pw/site-a/m1/p1/ack", b"for m1") in own)
    assert _wait(lambda: ("pw/site-a/m2/p1/ack", b"for m2") in theirs)
    assert spied == []
    assert all(k.startswith("pw/site-a/m1/") for k, _ in wild), wild


def test_worker_serves_only_its_slice(client):
    wa, wb = client("worker-wa"), client("worker-wb")
    got_a = _collect(wa, "pw/site-a/**/win")
    greedy = _collect(wb, "pw/**/win")  # worker b asking for every site
    edge = client("edge-site-a-m1")
    _settle(edge, "pw/site-a/m1/p1/win", got_a)
    edge.put("pw/site-a/m1/p1/win", b"w")
    assert _wait(lambda: ("pw/site-a/m1/p1/win", b"w") in got_a)
    assert greedy == []
    # a worker cannot publish acks outside its slice (forged acks for site-b edges)
    probe = client("api")
    alarms = _collect(probe, "pw/**/alarms")
    _settle(wa, "pw/site-a/m1/alarms", alarms)
    wa.put("pw/site-b/x/alarms", b"forged")
    wa.put("pw/site-a/m1/alarms", b"after")
    assert _wait(lambda: ("pw/site-a/m1/alarms", b"after") in alarms)
    assert ("pw/site-b/x/alarms", b"forged") not in alarms


def test_the_diagnoser_publishes_diagnoses_and_advisories_only(client):
    """Issue #16: on a secured bus the diagnoser's run diagnoses and alarm events reach the API; it
    cannot forge windows or acks, and an edge cannot forge a diagnosis."""
    api, worker = client("api"), client("worker-wa")
    diags, alarms = _collect(api, "pw/**/diagnosis"), _collect(api, "pw/**/alarms")
    wins, acks = _collect(worker, "pw/site-a/**/win"), _collect(client("edge-site-a-m1"), "pw/site-a/m1/*/ack")
    diagnoser, edge = client("diagnoser"), client("edge-site-a-m1")
    _settle(diagnoser, "pw/site-a/m1/diagnosis", diags)
    _settle(diagnoser, "pw/site-a/m1/alarms", alarms)
    _settle(edge, "pw/site-a/m1/p1/win", wins)
    diagnoser.put("pw/site-a/m1/p1/win", b"forged")
    diagnoser.put("pw/site-a/m1/p1/ack", b"forged")
    edge.put("pw/site-a/m1/diagnosis", b"forged")
    diagnoser.put("pw/site-a/m1/diagnosis", b"after")
    edge.put("pw/site-a/m1/p1/win", b"after")
    assert _wait(lambda: ("pw/site-a/m1/diagnosis", b"after") in diags and ("pw/site-a/m1/p1/win", b"after") in wins)
    assert b"forged" not in [p for _, p in diags + wins + acks], (diags, wins, acks)


def _refused(endpoint: str, config: Path | None) -> bool:
    try:
        zs = open_session("client", connect=[endpoint], config_file=config)
    except zenoh.ZError:
        return True
    zs.close()
    return False


def test_connections_without_the_right_credentials_are_refused(pki, router, tmp_path):
    z = pki / "zenoh"
    assert not _refused(router, z / "edge-site-a-m1.json5")  # the control: the real file connects
    # plain TCP to the TLS port, TLS without a client certificate, a wrong password, another CA
    assert _refused(router.replace("tls/", "tcp/"), None)
    conf = json.loads((z / "edge-site-a-m1.json5").read_text())
    no_cert = {"transport": {"link": {"tls": {"root_ca_certificate": conf["transport"]["link"]["tls"]["root_ca_certificate"]}},
                             "auth": conf["transport"]["auth"]}}
    (tmp_path / "nocert.json5").write_text(json.dumps(no_cert))
    assert _refused(router, tmp_path / "nocert.json5")
    bad_pw = json.loads(json.dumps(conf))
    bad_pw["transport"]["auth"]["usrpwd"]["password"] = "guess"
    (tmp_path / "badpw.json5").write_text(json.dumps(bad_pw))
    assert _refused(router, tmp_path / "badpw.json5")
    other = tmp_path / "other"
    write_bus_files(other, [parse_edge("site-a/m1")], ["localhost"])
    assert _refused(router, other / "zenoh" / "edge-site-a-m1.json5")


def test_rotation_reissues_leaves_from_the_same_ca(pki, tmp_path):
    copy = tmp_path / "pki"
    shutil.copytree(pki, copy)
    for f in copy.glob("zenoh/*.json5"):  # the generated configs name absolute paths: point them at the copy
        f.write_text(f.read_text().replace(str(pki), str(copy)))
    ca_before = (copy / "ca.pem").read_bytes()
    edge_before = (copy / "edge-site-a-m1.pem").read_bytes()
    write_bus_files(copy, [parse_edge("site-a/m1")], ["localhost"])
    assert (copy / "ca.pem").read_bytes() == ca_before
    assert (copy / "edge-site-a-m1.pem").read_bytes() != edge_before
    write_bus_files(copy, [parse_edge("site-a/m1")], ["localhost"], new_ca=True)
    assert (copy / "ca.pem").read_bytes() != ca_before


def test_api_sees_edge_presence_and_an_edge_cannot_claim_another_machine(client):
    api = client("api")
    alive: list[str] = []
    api.liveliness().declare_subscriber("pw/*/*/@alive", lambda s: alive.append(str(s.key_expr)), history=True)
    m1 = client("edge-site-a-m1")
    m1.liveliness().declare_token("pw/site-a/m2/@alive")  # a lie: refused by the router
    m1.liveliness().declare_token("pw/site-a/m1/@alive")
    assert _wait(lambda: "pw/site-a/m1/@alive" in alive), alive
    assert "pw/site-a/m2/@alive" not in alive


def test_the_certs_command_writes_every_file(tmp_path):
    from typer.testing import CliRunner

    from polewatch.cli import app

    out = tmp_path / "bus"
    res = CliRunner().invoke(app, ["certs", "--out", str(out), "--edge", "site-a/fan-1", "--worker", "wa=pw/site-a/**"])
    assert res.exit_code == 0, res.output
    for name in ("ca.pem", "router.pem", "edge-site-a-fan-1.pem", "worker-wa.pem", "api.pem", "diagnoser.pem",
                 "opcua.der", "zenoh/router.json5", "zenoh/edge-site-a-fan-1.json5", "zenoh/diagnoser.json5",
                 "zenoh/users.txt"):
        assert (out / name).is_file(), name
    assert (out / "edge-site-a-fan-1.key").stat().st_mode & 0o077 == 0  # keys readable by the owner only
    acl = json.loads((out / "zenoh" / "router.json5").read_text())["access_control"]
    assert acl["default_permission"] == "deny"
    assert {s["id"] for s in acl["subjects"]} == {"subject:edge:site-a:fan-1", "subject:worker:wa", "subject:api",
                                                  "subject:diagnoser"}
    bad = CliRunner().invoke(app, ["certs", "--out", str(out), "--edge", "site-a/*"])
    assert bad.exit_code != 0 and "machine name" in bad.output
