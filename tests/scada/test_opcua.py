"""OPC UA gateway against a real asyncua client on loopback."""
from __future__ import annotations

import asyncio

import pytest
from asyncua import Client, ua
from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256

from polewatch.commands.certs import issue_opcua
from schemas.alarms import AlarmRuleIn, RuleKind, RuleSpec
from schemas.bus import free_tcp_port
from service.alarms import create_rule
from service.api.auth import create_token
from service.opcua.gateway import Gateway
from service.store.db import init_db, make_engine, session_factory
from service.store.repository import find_machine
from tests.scada.seeding import store_window


class _Events:
    def __init__(self) -> None:
        self.items: list = []

    def event_notification(self, event) -> None:
        self.items.append(event)


@pytest.mark.timeout(60)
def test_client_reads_state_and_receives_an_alarm_event(tmp_path):
    engine = make_engine(f"sqlite:///{tmp_path / 'pw.db'}")
    init_db(engine)
    sf = session_factory(engine)
    store_window(sf, 's1', 'pump', 0, zeta=0.05)
    with sf() as s:
        mid = find_machine(s, "s1", "pump")
        create_rule(s, AlarmRuleIn(name="damping floor", machine_id=mid,
                                   spec=RuleSpec(kind=RuleKind.damping_floor, alert=0.02)))
        s.commit()
        token = create_token(s, "viewer", "scada")
    # the gateway serves Basic256Sha256 only, users are API tokens (docs/security.md)
    for d, uri in ((tmp_path / "server", "urn:polewatch:opcua"), (tmp_path / "client", "urn:polewatch:scada")):
        d.mkdir()
        issue_opcua(d, ["127.0.0.1"], uri)
    endpoint = f"opc.tcp://127.0.0.1:{free_tcp_port()}/polewatch/"
    gw = Gateway(sf, endpoint=endpoint, poll_s=0.1, certificate=tmp_path / "server" / "opcua.der",
                 private_key=tmp_path / "server" / "opcua-key.pem")

    async def scenario() -> None:
        stop = asyncio.Event()
        task = asyncio.create_task(gw.run(stop))
        try:
            await asyncio.wait_for(gw.ready.wait(), 20)
            await asyncio.sleep(0.5)
            client = Client(endpoint)
            client.application_uri = "urn:polewatch:scada"
            await client.set_security(SecurityPolicyBasic256Sha256, str(tmp_path / "client" / "opcua.der"),
                                      str(tmp_path / "client" / "opcua-key.pem"),
                                      server_certificate=str(tmp_path / "server" / "opcua.der"))
            client.set_user("scada")
            client.set_password(token)
            async with client:
                idx = await client.get_namespace_index("urn:polewatch")
                machine = await client.nodes.objects.get_child([f"{idx}:PoleWatch", f"{idx}:s1.pump"])
                status = await (await machine.get_child(f"{idx}:Status")).read_value()
                assert status == "ok"
                f = await (await machine.get_child([f"{idx}:Modes", f"{idx}:p1.x.mode0", f"{idx}:F_Hz"])).read_value()
                assert f == pytest.approx(44.0)
                handler = _Events()
                sub = await client.create_subscription(50, handler)
                await sub.subscribe_events(machine, ua.ObjectIds.AlarmConditionType)
                await asyncio.sleep(0.3)
                store_window(sf, 's1', 'pump', 1, zeta=0.005)  # below the damping floor: the rule fires
                for _ in range(100):
                    if handler.items:
                        break
                    await asyncio.sleep(0.05)
                assert handler.items, "no alarm event reached the OPC UA client"
                ev = handler.items[0]
                assert ev.Severity == 500
                assert "damping floor" in str(ev.ConditionName)
                for _ in range(40):
                    if await (await machine.get_child(f"{idx}:Status")).read_value() == "alert":
                        break
                    await asyncio.sleep(0.05)
                assert await (await machine.get_child(f"{idx}:Status")).read_value() == "alert"
        finally:
            stop.set()
            await asyncio.wait_for(task, 20)

    asyncio.run(scenario())
    assert gw.events_fired >= 1
    engine.dispose()
