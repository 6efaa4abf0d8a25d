"""A secured asyncua client and a gateway in its own thread, for the OPC UA tests (issue #16 and on)."""
from __future__ import annotations

import asyncio
import threading
import time
from contextlib import contextmanager
from pathlib import Path

from asyncua import Client, ua
from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256

from polewatch.commands.certs import issue_opcua
from schemas.bus import free_tcp_port
from service.opcua.gateway import Gateway

CLIENT_URI = "urn:polewatch:scada"


@contextmanager
def running_gateway(sf, tmp: Path, poll_s: float = 0.1):
    """A gateway over ``sf`` on a free loopback port, in a thread with its own event loop;
    yields (gateway, endpoint, certificate directory). Certificates are issued under ``tmp``."""
    for d, uri in ((tmp / "server", "urn:polewatch:opcua"), (tmp / "client", CLIENT_URI)):
        d.mkdir(exist_ok=True)
        issue_opcua(d, ["127.0.0.1"], uri)
    endpoint = f"opc.tcp://127.0.0.1:{free_tcp_port()}/polewatch/"
    gw = Gateway(sf, endpoint=endpoint, poll_s=poll_s, certificate=tmp / "server" / "opcua.der",
                 private_key=tmp / "server" / "opcua-key.pem")
    loop = asyncio.new_event_loop()
    stop = asyncio.Event()
    thread = threading.Thread(target=loop.run_until_complete, args=(gw.run(stop),), daemon=True)
    thread.start()
    deadline = time.monotonic() + 60
    while not gw.ready.is_set() and thread.is_alive() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert gw.ready.is_set(), "the OPC UA gateway did not start"
    try:
        yield gw, endpoint, tmp
    finally:
        loop.call_soon_threadsafe(stop.set)
        thread.join(30)


async def client(endpoint: str, tmp: Path, user: str, token: str) -> Client:
    """A Basic256Sha256 client logging in with an API token (not connected yet: ``async with``)."""
    c = Client(endpoint)
    c.application_uri = CLIENT_URI
    await c.set_security(SecurityPolicyBasic256Sha256, str(tmp / "client" / "opcua.der"),
                         str(tmp / "client" / "opcua-key.pem"), server_certificate=str(tmp / "server" / "opcua.der"))
    c.set_user(user)
    c.set_password(token)
    return c


async def child(c: Client, path: list[str], timeout: float = 30.0):
    """The node at ``path`` under Objects, waiting for the gateway to create it (its first poll runs
    after it is ready, and a machine's nodes appear at the poll after its first row)."""
    deadline = asyncio.get_running_loop().time() + timeout
    while True:
        try:
            return await c.nodes.objects.get_child(path)
        except ua.UaStatusCodeError:
            if asyncio.get_running_loop().time() > deadline:
                raise
            await asyncio.sleep(0.05)


async def read_last_diagnosis(c: Client, site: str, machine: str) -> dict:
    """{Cause, Gain, Time, RunId} of one machine's LastDiagnosis object, in one Read request: four
    reads one after another can straddle a gateway update (an old Cause beside a new RunId); the
    gateway writes RunId last, so one request that sees the new RunId sees the rest of it too."""
    idx = await c.get_namespace_index("urn:polewatch")
    obj = await child(c, [f"{idx}:PoleWatch", f"{idx}:{site}.{machine}", f"{idx}:LastDiagnosis"])
    names = ("Cause", "Gain", "Time", "RunId")
    nodes = [await obj.get_child(f"{idx}:{name}") for name in names]
    return dict(zip(names, await c.read_values(nodes), strict=True))
