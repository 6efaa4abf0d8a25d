"""The OPC UA gateway against real asyncua clients on loopback: signed/encrypted endpoints only,
API tokens as users (no permissive default), a read-only address space, updates that go on."""
from __future__ import annotations

import asyncio
import threading
import time
from datetime import UTC

import pytest
from asyncua import Client, ua
from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256

from polewatch.commands.certs import issue_opcua
from schemas.bus import free_tcp_port
from service.api.auth import create_token
from service.opcua.gateway import Gateway
from service.store.db import init_db, make_engine, session_factory
from tests.scada.seeding import store_window

CLIENT_URI = "urn:polewatch:test-client"


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    """One gateway for the module (its start-up is most of the cost), in a thread with its own loop;
    each test uses its own machine and token, so the tests do not depend on each other."""
    tmp = tmp_path_factory.mktemp("opcua")
    server_dir, client_dir = tmp / "server", tmp / "client"
    server_dir.mkdir()
    client_dir.mkdir()
    issue_opcua(server_dir, ["127.0.0.1", "localhost"], "urn:polewatch:opcua")
    issue_opcua(client_dir, ["127.0.0.1"], CLIENT_URI)
    engine = make_engine(f"sqlite:///{tmp / 'pw.db'}")
    init_db(engine)
    sf = session_factory(engine)
    for machine in MACHINES:
        store_window(sf, "s1", machine, 0, zeta=0.05)
    with sf() as s:
        tokens = {name: create_token(s, role, f"{name}-scada") for name, role in
                  (("viewer", "viewer"), ("admin", "admin"), ("revoked", "viewer"))}
    endpoint = f"opc.tcp://127.0.0.1:{free_tcp_port()}/polewatch/"
    gw = Gateway(sf, endpoint=endpoint, poll_s=0.1, certificate=server_dir / "opcua.der",
                 private_key=server_dir / "opcua-key.pem")
    loop = asyncio.new_event_loop()
    stop = asyncio.Event()
    thread = threading.Thread(target=loop.run_until_complete, args=(gw.run(stop),), daemon=True)
    thread.start()
    deadline = time.monotonic() + 60
    while not gw.ready.is_set() and thread.is_alive() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert gw.ready.is_set(), "the OPC UA gateway did not start"
    yield {"gw": gw, "sf": sf, "tokens": tokens, "endpoint": endpoint, "server": server_dir, "client": client_dir}
    loop.call_soon_threadsafe(stop.set)
    thread.join(30)
    engine.dispose()


MACHINES = ("pump", "fan", "mill")


def run_with_gateway(setup, scenario) -> None:
    asyncio.run(scenario())


async def secure_client(setup, user: str | None, password: str | None,
                        mode=ua.MessageSecurityMode.SignAndEncrypt) -> Client:
    c = Client(setup["endpoint"], timeout=10)
    c.application_uri = CLIENT_URI
    await c.set_security(SecurityPolicyBasic256Sha256, str(setup["client"] / "opcua.der"),
                         str(setup["client"] / "opcua-key.pem"), server_certificate=str(setup["server"] / "opcua.der"),
                         mode=mode)
    if user is not None:
        c.set_user(user)
    if password is not None:
        c.set_password(password)
    return c


async def _eventually(read, want, timeout: float = 10.0):
    got = None
    for _ in range(int(timeout / 0.05)):
        got = await read()
        if want(got):
            return got
        await asyncio.sleep(0.05)
    return got


async def _machine_node(client: Client, machine: str):
    idx = await client.get_namespace_index("urn:polewatch")
    node = await _eventually(lambda: _child(client, idx, machine), lambda n: n is not None)
    return idx, node


async def _child(client: Client, idx: int, machine: str):
    try:
        return await client.nodes.objects.get_child([f"{idx}:PoleWatch", f"{idx}:s1.{machine}"])
    except ua.UaError:
        return None


@pytest.mark.timeout(120)
def test_only_signed_and_encrypted_endpoints_are_offered(setup):
    async def scenario() -> None:
        endpoints = await Client(setup["endpoint"], timeout=10).connect_and_get_server_endpoints()
        assert endpoints
        assert {e.SecurityPolicyUri.rsplit("#", 1)[-1] for e in endpoints} == {"Basic256Sha256"}
        assert {e.SecurityMode for e in endpoints} == {ua.MessageSecurityMode.Sign, ua.MessageSecurityMode.SignAndEncrypt}
        tokens = {p.TokenType for e in endpoints for p in e.UserIdentityTokens}
        assert tokens == {ua.UserTokenType.UserName}
        with pytest.raises(Exception):  # noqa: B017 (asyncua raises different errors for a channel with no security)
            async with Client(setup["endpoint"], timeout=5):
                pass

    run_with_gateway(setup, scenario)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("user,password", [("admin", "admin"), ("admin", "anything"), (None, None),
                                           ("viewer-scada", "pw_" + "x" * 43), ("someone", "TOKEN")])
def test_logins_without_a_live_token_of_that_name_are_refused(setup, user, password):
    password = setup["tokens"]["viewer"] if password == "TOKEN" else password  # a real token, wrong name

    async def scenario() -> None:
        c = await secure_client(setup, user, password)
        with pytest.raises(ua.UaError):
            async with c:
                pass

    run_with_gateway(setup, scenario)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("role,mode,machine", [("viewer", ua.MessageSecurityMode.Sign, "pump"),
                                               ("admin", ua.MessageSecurityMode.SignAndEncrypt, "fan")],
                         ids=["viewer-Sign", "admin-SignAndEncrypt"])
def test_a_token_user_reads_but_cannot_write_or_delete_and_updates_go_on(setup, role, mode, machine):
    async def scenario() -> None:
        c = await secure_client(setup, f"{role}-scada", setup["tokens"][role], mode)
        async with c:
            idx, node = await _machine_node(c, machine)
            zeta = await node.get_child([f"{idx}:Modes", f"{idx}:p1.x.mode0", f"{idx}:Zeta"])
            assert await _eventually(zeta.read_value, lambda v: v == pytest.approx(0.05)) == pytest.approx(0.05)
            with pytest.raises(ua.UaStatusCodeError):
                await zeta.write_value(0.5)
            with pytest.raises(ua.UaStatusCodeError):
                await c.delete_nodes([node], recursive=True)
            with pytest.raises(ua.UaStatusCodeError):
                await c.nodes.objects.add_folder(idx, "Intruder")
            store_window(setup["sf"], "s1", machine, 1, zeta=0.07)  # the gateway keeps updating
            assert await _eventually(zeta.read_value, lambda v: v == pytest.approx(0.07)) == pytest.approx(0.07)

    run_with_gateway(setup, scenario)


@pytest.mark.timeout(120)
def test_the_update_loop_recreates_nodes_that_are_gone(setup):
    """Even a node removed behind the gateway's back (no client can) does not stop the updates."""
    async def scenario() -> None:
        c = await secure_client(setup, "viewer-scada", setup["tokens"]["viewer"])
        async with c:
            idx, node = await _machine_node(c, "mill")
            errors_before = setup["gw"].update_errors
            status = await node.get_child(f"{idx}:Status")
            await setup["gw"].server.delete_nodes([setup["gw"].server.get_node(status.nodeid)])
            store_window(setup["sf"], "s1", "mill", 1, zeta=0.09)

            async def zeta_now():
                m = await _child(c, idx, "mill")
                if m is None:
                    return None
                try:
                    z = await m.get_child([f"{idx}:Modes", f"{idx}:p1.x.mode0", f"{idx}:Zeta"])
                    await m.get_child(f"{idx}:Status")
                    return await z.read_value()
                except ua.UaError:
                    return None

            assert await _eventually(zeta_now, lambda v: v is not None and abs(v - 0.09) < 1e-9) == pytest.approx(0.09)
        assert setup["gw"].update_errors > errors_before

    run_with_gateway(setup, scenario)


@pytest.mark.timeout(120)
def test_a_revoked_token_is_refused(setup):
    from datetime import datetime

    from sqlalchemy import update

    from service.api.auth import hash_token
    from service.store.models import ApiToken

    with setup["sf"]() as s:
        s.execute(update(ApiToken).where(ApiToken.token_hash == hash_token(setup["tokens"]["revoked"]))
                  .values(revoked_at=datetime.now(UTC)))
        s.commit()

    async def scenario() -> None:
        c = await secure_client(setup, "revoked-scada", setup["tokens"]["revoked"])
        with pytest.raises(ua.UaError):
            async with c:
                pass

    run_with_gateway(setup, scenario)
