"""OPC UA server exposing per-machine state, latest poles per mode, and alarms as A&C events.

Address space (namespace ``urn:polewatch``)::

    Objects/PoleWatch/<site>.<machine>/
        Status (String: ok | alert | danger | not_ok | no_data), ActiveAlarms, UnacknowledgedAlarms (Int32),
        WorstAlarm (String), LastUpdate (DateTime, UTC)
        Modes/<point>.<channel>.mode<k>/  F_Hz, Zeta, F_Sd, Zeta_Sd (Double, SI: Hz and -)
        LastDiagnosis/  Cause (String), Gain (Double), Time (DateTime), RunId (Int32)  (service.opcua.diagnosis)

Every stored alarm transition is fired as an ``AlarmConditionType`` event from its machine's
object (and therefore seen by subscribers of the Server object too), with Severity 800 for danger,
500 for alert, 100 for a return to normal, ConditionName = the rule name, ActiveState/AckedState set.
The gateway only reads the store (polling), so it runs beside any number of workers and APIs;
acknowledging stays with the REST API, where the operator's identity is checked.

Security (:mod:`service.opcua.security`): Basic256Sha256 Sign / SignAndEncrypt only, users are API
tokens, the address space is read-only for every client. The update loop survives a node that
is gone anyway (it re-creates the machine's nodes) and one machine's failure never stops the others.
"""
from __future__ import annotations

import asyncio
import logging
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

from asyncua import Server, ua

from schemas.alarms import ACTIVE_STATES, AlarmEventOut
from service.alarms import list_events
from service.api.state import machine_states
from service.opcua.diagnosis import DiagnosisNodes, LastDiagnoses, add_diagnosis_nodes, write_diagnosis
from service.opcua.security import SECURITY_POLICIES, ReadOnlyRuleset, TokenUserManager
from service.store.machines import list_machines

log = logging.getLogger("polewatch.opcua")

NAMESPACE = "urn:polewatch"
DEFAULT_ENDPOINT = "opc.tcp://127.0.0.1:4840/polewatch/"
_SEVERITY = {"danger": 800, "alert": 500, None: 100}
_ACTIVE = {s.value for s in ACTIVE_STATES}


@dataclass
class _MachineNodes:
    obj: object
    vars: dict[str, object]
    modes_folder: object
    modes: dict[str, dict[str, object]] = field(default_factory=dict)
    diagnosis: DiagnosisNodes | None = None


@dataclass
class Gateway:
    session_factory: object
    endpoint: str = DEFAULT_ENDPOINT
    poll_s: float = 0.5
    certificate: Path | None = None  # DER or PEM application certificate (required)
    private_key: Path | None = None
    events_fired: int = 0
    update_errors: int = 0

    application_uri: str = "urn:polewatch:opcua"

    def __post_init__(self) -> None:
        self._machines: dict[int, _MachineNodes] = {}
        self._generators: dict[int, object] = {}
        self._last_event_id: int | None = None
        self._diagnoses = LastDiagnoses()
        self.ready = asyncio.Event()

    async def run(self, stop: asyncio.Event) -> None:
        if self.certificate is None or self.private_key is None:
            raise ValueError("the OPC UA gateway needs its certificate and private key (polewatch certs)")
        server = Server(user_manager=TokenUserManager(self.session_factory))
        await server.init()
        server.set_endpoint(self.endpoint)
        server.set_server_name("PoleWatch")
        await server.set_application_uri(self.application_uri)
        await server.load_certificate(str(self.certificate))
        await server.load_private_key(str(self.private_key))
        server.set_security_policy(SECURITY_POLICIES, permission_ruleset=ReadOnlyRuleset())
        server.set_identity_tokens([ua.UserNameIdentityToken])
        self._idx = await server.register_namespace(NAMESPACE)
        self._server = server
        self.server = server  # for tests and embedding; clients never reach this object
        self._root = await server.nodes.objects.add_folder(self._idx, "PoleWatch")
        # Start after the newest stored event: a restarted gateway does not replay history as new alarms.
        with self.session_factory() as s:
            past = list_events(s, limit=1_000_000)
            self._last_event_id = past[-1].id if past else 0
        async with server:
            self.ready.set()
            while not stop.is_set():
                try:
                    await self._refresh()
                except Exception as exc:  # noqa: BLE001 (a store hiccup must not stop the OPC UA server)
                    log.warning("OPC UA refresh failed: %s", exc)
                try:
                    await asyncio.wait_for(stop.wait(), self.poll_s)
                except TimeoutError:
                    pass

    async def _refresh(self) -> None:
        with self.session_factory() as s:
            states = machine_states(s, list_machines(s), None)
            events = list_events(s, after_id=self._last_event_id, limit=1000)
            self._diagnoses.refresh(s)
        for st in states:
            try:
                await self._update_machine(st)
            except Exception as exc:  # noqa: BLE001 (one machine's nodes (gone, broken) must not stop the others)
                self.update_errors += 1
                log.warning("OPC UA update of %s.%s failed (%s): its nodes are re-created", st.site, st.machine, exc)
                await self._forget_machine(st.machine_id)
        for ev in events:
            await self._fire(ev)
            self._last_event_id = ev.id

    async def _forget_machine(self, machine_id: int) -> None:
        nodes = self._machines.pop(machine_id, None)
        self._generators.pop(machine_id, None)
        if nodes is not None:
            try:
                await self._server.delete_nodes([nodes.obj], recursive=True)
            except Exception:  # noqa: BLE001 (already (partly) gone: that is why we are here)
                pass

    async def _update_machine(self, st) -> None:
        nodes = self._machines.get(st.machine_id) or await self._add_machine(st.machine_id, f"{st.site}.{st.machine}")
        await nodes.vars["Status"].write_value(st.status.value if hasattr(st.status, "value") else str(st.status))
        await nodes.vars["ActiveAlarms"].write_value(ua.Variant(st.active_alarms, ua.VariantType.Int32))
        await nodes.vars["UnacknowledgedAlarms"].write_value(ua.Variant(st.unacknowledged_alarms, ua.VariantType.Int32))
        worst = "" if st.worst_alarm is None else f"{st.worst_alarm.level}:{st.worst_alarm.rule}"
        await nodes.vars["WorstAlarm"].write_value(worst)
        if st.last_update is not None:
            await nodes.vars["LastUpdate"].write_value(ua.Variant(st.last_update, ua.VariantType.DateTime))
        for mode in st.modes:
            name = f"{mode.point}.{mode.channel}.mode{mode.mode}"
            mvars = nodes.modes.get(name) or await self._add_mode(nodes, name)
            for var, value in (("F_Hz", mode.f_hz), ("Zeta", mode.zeta), ("F_Sd", mode.f_sd), ("Zeta_Sd", mode.zeta_sd)):
                await mvars[var].write_value(float(value))
        if nodes.diagnosis is not None:
            await write_diagnosis(nodes.diagnosis, self._diagnoses.get(st.machine_id))

    async def _add_machine(self, machine_id: int, name: str) -> _MachineNodes:
        obj = await self._root.add_object(self._idx, name)
        variables = {
            "Status": await obj.add_variable(self._idx, "Status", "no_data"),
            "ActiveAlarms": await obj.add_variable(self._idx, "ActiveAlarms", 0, ua.VariantType.Int32),
            "UnacknowledgedAlarms": await obj.add_variable(self._idx, "UnacknowledgedAlarms", 0, ua.VariantType.Int32),
            "WorstAlarm": await obj.add_variable(self._idx, "WorstAlarm", ""),
            "LastUpdate": await obj.add_variable(self._idx, "LastUpdate", datetime.fromtimestamp(0, UTC),
                                                 ua.VariantType.DateTime),
        }
        nodes = _MachineNodes(obj, variables, await obj.add_folder(self._idx, "Modes"),
                              diagnosis=await add_diagnosis_nodes(obj, self._idx))
        self._machines[machine_id] = nodes
        self._generators[machine_id] = await self._server.get_event_generator(ua.ObjectIds.AlarmConditionType, obj)
        return nodes

    async def _add_mode(self, nodes: _MachineNodes, name: str) -> dict[str, object]:
        obj = await nodes.modes_folder.add_object(self._idx, name)
        mvars = {v: await obj.add_variable(self._idx, v, 0.0) for v in ("F_Hz", "Zeta", "F_Sd", "Zeta_Sd")}
        nodes.modes[name] = mvars
        return mvars

    async def _fire(self, ev: AlarmEventOut) -> None:
        if ev.machine_id not in self._machines:
            await self._add_machine(ev.machine_id, f"{ev.site}.{ev.machine}")
        gen = self._generators[ev.machine_id]
        level = ev.level.value if ev.level is not None else None
        active = ev.to_state.value in _ACTIVE and ev.to_state.value != "rtn_unack"
        e = gen.event
        e.Severity = _SEVERITY.get(level if active else None, 100)
        e.ConditionName = ev.rule_name
        e.SourceName = f"{ev.site}/{ev.machine}/{ev.point}/{ev.channel}"
        e.Retain = ev.to_state.value != "normal"
        for attr, value in (("ActiveState/Id", active),
                            ("AckedState/Id", ev.to_state.value in ("ack", "normal", "shelved", "out_of_service"))):
            if hasattr(e, attr):
                setattr(e, attr, value)
        text = ev.message or f"{ev.rule_name} {ev.event}: {ev.from_state.value} -> {ev.to_state.value}"
        await gen.trigger(time_attr=ev.t, message=text)
        self.events_fired += 1
