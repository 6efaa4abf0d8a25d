"""The last run diagnosis of each machine in the OPC UA address space (issue #16)::

    Objects/PoleWatch/<site>.<machine>/LastDiagnosis/
        Cause (String: none | unexplained | the named fault; "" before the first diagnosis)
        Gain (Double [-]: held-out error reduction of the cause, 0..1), Time (DateTime UTC: when
        the report was stored), RunId (Int32: store id of the diagnosed run, 0 before the first)

Read-only like every other node. The gateway asks the store for the newest report id on every
poll (one primary-key probe) and re-reads the fleet's last diagnoses only when it changed, so a
thousand machines cost nothing between diagnoses; a machine's nodes are written only when its last
report changes (or its nodes were re-created). RunId is written last: a client that reads the four
in one Read request and sees a new RunId sees that report's Cause, Gain and Time with it.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from datetime import UTC, datetime

from asyncua import ua

from schemas.runs import DiagnosisOut
from service.store.runs import last_diagnoses, latest_report_id

EPOCH = datetime.fromtimestamp(0, UTC)


@dataclass
class DiagnosisNodes:
    vars: dict[str, object]
    report_id: int | None = None  # the report the values show (None: defaults)


async def add_diagnosis_nodes(machine_obj, idx: int) -> DiagnosisNodes:
    obj = await machine_obj.add_object(idx, "LastDiagnosis")
    return DiagnosisNodes({
        "Cause": await obj.add_variable(idx, "Cause", ""),
        "Gain": await obj.add_variable(idx, "Gain", 0.0, ua.VariantType.Double),
        "Time": await obj.add_variable(idx, "Time", EPOCH, ua.VariantType.DateTime),
        "RunId": await obj.add_variable(idx, "RunId", 0, ua.VariantType.Int32),
    })


async def write_diagnosis(nodes: DiagnosisNodes, last: DiagnosisOut | None) -> None:
    if last is None or last.id == nodes.report_id:
        return
    v = nodes.vars
    await v["Cause"].write_value(last.cause or "")
    await v["Gain"].write_value(ua.Variant(float(last.gain) if last.gain is not None else 0.0, ua.VariantType.Double))
    await v["Time"].write_value(ua.Variant(last.created_at, ua.VariantType.DateTime))
    await v["RunId"].write_value(ua.Variant(last.run_id or 0, ua.VariantType.Int32))
    nodes.report_id = last.id


@dataclass
class LastDiagnoses:
    """{machine_id: its last diagnosis}, re-read only when a newer report exists."""

    by_machine: dict[int, DiagnosisOut] = field(default_factory=dict)
    seen_id: int = -1

    def refresh(self, session) -> None:
        newest = latest_report_id(session)
        if newest == self.seen_id:
            return
        self.by_machine = {d.machine_id: d.last for d in last_diagnoses(session) if d.last is not None}
        self.seen_id = newest

    def get(self, machine_id: int) -> DiagnosisOut | None:
        return self.by_machine.get(machine_id)
