"""The OPC UA gateway against real asyncua clients on loopback: signed/encrypted endpoints only,
API tokens as users (no permissive default), a read-only address space, updates that go on."""
from __future__ import annotations

import asyncio
from pathlib import Path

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
def pki(tmp_path_factory) -> tuple[Path, Path]:
    server_dir, client_dir = tmp_path_factory.mktemp("opcua-server"), tmp_path_factory.mktemp("opcua-client")
    issue_opcua(server_dir, ["127.0.0.1", "localhost"], "urn:polewatch:opcua")
    issue_opcua(client_dir, ["127.0.0.1"], CLIENT_URI)
    return server_dir, client_dir


@pytest.fixture
def setup(tmp_path, pki):
    engine = make_engine(f"sqlite:///{tmp_path / 'pw.db'}")
    init_db(engine)
    sf = session_factory(engine)
    store_window(sf, "s1", "pump", 0, zeta=0.05)
    with sf() as s:
        tokens = {role: create_token(s, role, f"{role}-scada") for role in ("viewer", "admin")}
    server_dir, client_dir = pki
    endpoint = f"opc.tcp://127.0.0.1:{free_tcp_port()}/polewatch/"
    gw = Gateway(sf, endpoint=endpoint, poll_s=0.1, certificate=server_dir / "opcua.der",
                 private_key=server_dir / "opcua-key.pem")
    yield {"gw": gw, "sf": sf, "tokens": tokens, "endpoint": endpoint, "server": server_dir, "client": client_dir}
    engine.dispose()


def run_with_gateway(setup, scenario) -> None:
    async def main() -> None:
        stop = asyncio.Event()
        task = asyncio.create_task(setup["gw"].run(stop))
        try:
            await asyncio.wait_for(setup["gw"].ready.wait(), 20)
            await scenario()
        finally:
            stop.set()
            await asyncio.wait_for(task, 20)

    asyncio.run(main())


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


async def _status_node(client: Client):
    idx = await client.get_namespace_index("urn:polewatch")
    machine = await _eventually(lambda: _child(client, idx), lambda n: n is not None)
    return idx, machine


async def _child(client: Client, idx: int):
    try:
        return await client.nodes.objects.get_child([f"{idx}:PoleWatch", f"{idx}:s1.pump"])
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
        with pytest.raises(Exception):  # asyncua raises different errors for a channel with no security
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
@pytest.mark.parametrize("role,mode", [("viewer", ua.MessageSecurityMode.Sign),
                                       ("admin", ua.MessageSecurityMode.SignAndEncrypt)],
                         ids=["viewer-Sign", "admin-SignAndEncrypt"])
def test_a_token_user_reads_but_cannot_write_or_delete_and_updates_go_on(setup, role, mode):
    async def scenario() -> None:
        c = await secure_client(setup, f"{role}-scada", setup["tokens"][role], mode)
        async with c:
            idx, machine = await _status_node(c)
            zeta = await machine.get_child([f"{idx}:Modes", f"{idx}:p1.x.mode0", f"{idx}:Zeta"])
            assert await _eventually(zeta.read_value, lambda v: v == pytest.approx(0.05)) == pytest.approx(0.05)
            with pytest.raises(ua.UaStatusCodeError):
                await zeta.write_value(0.5)
            with pytest.raises(ua.UaStatusCodeError):
                await c.delete_nodes([machine], recursive=True)
            with pytest.raises(ua.UaStatusCodeError):
                await c.nodes.objects.add_folder(idx, "Intruder")
            store_window(setup["sf"], "s1", "pump", 1, zeta=0.07)  # the gateway keeps updating
            assert await _eventually(zeta.read_value, lambda v: v == pytest.approx(0.07)) == pytest.approx(0.07)

    run_with_gateway(setup, scenario)


@pytest.mark.timeout(120)
def test_the_update_loop_recreates_nodes_that_are_gone(setup):
    """Even a node removed behind the gateway's back (no client can) does not stop the updates."""
    async def scenario() -> None:
        c = await secure_client(setup, "viewer-scada", setup["tokens"]["viewer"])
        async with c:
            idx, machine = await _status_node(c)
            status = await machine.get_child(f"{idx}:Status")
            await setup["gw"].server.delete_nodes([setup["gw"].server.get_node(status.nodeid)])
            store_window(setup["sf"], "s1", "pump", 1, zeta=0.09)

            async def zeta_now():
                m = await _child(c, idx)
                if m is None:
                    return None
                try:
                    z = await m.get_child([f"{idx}:Modes", f"{idx}:p1.x.mode0", f"{idx}:Zeta"])
                    await m.get_child(f"{idx}:Status")
                    return await z.read_value()
                except ua.UaError:
                    return None

            assert await _eventually(zeta_now, lambda v: v is not None and abs(v - 0.09) < 1e-9) == pytest.approx(0.09)
        assert setup["gw"].update_errors >= 1

    run_with_gateway(setup, scenario)


@pytest.mark.timeout(120)
def test_a_revoked_token_is_refused(setup):
    from datetime import datetime, timezone

    from sqlalchemy import update

    from service.api.auth import hash_token
    from service.store.models import ApiToken

    with setup["sf"]() as s:
        s.execute(update(ApiToken).where(ApiToken.token_hash == hash_token(setup["tokens"]["viewer"]))
                  .values(revoked_at=datetime.now(timezone.utc)))
        s.commit()

    async def scenario() -> None:
        c = await secure_client(setup, "viewer-scada", setup["tokens"]["viewer"])
        with pytest.raises(ua.UaError):
            async with c:
                pass

    run_with_gateway(setup, scenario)
