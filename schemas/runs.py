"""Runs (startups, coastdowns) and their diagnoses at the API's edge (issue #16).

A run is a transient the edge named with a ``run_id``; once it is over (``closed``) a diagnosis job
is queued for it, and the job's report names the cause of what the machine's calibrated model gets
wrong (``none``: nothing significant). Times are UTC ISO-8601 at the edge, with the store's exact
UTC nanoseconds beside them (``*_ns``); speeds in rpm where a name says ``_rpm``; the gain is the
dimensionless held-out error reduction of the named cause (0..1).
"""
from __future__ import annotations

from datetime import datetime
from enum import Enum
from typing import Any

from pydantic import BaseModel, ConfigDict, Field


class _Out(BaseModel):
    model_config = ConfigDict(from_attributes=True)


class DiagnosisStatus(str, Enum):
    """Where the diagnosis of a run is: no job yet, queued, being computed, stored, or given up."""

    none = "none"
    queued = "queued"
    running = "running"
    done = "done"
    failed = "failed"


class RunDiagnosis(_Out):
    status: DiagnosisStatus = Field(description="none (no job: the run is not closed yet or was never queued), "
                                    "queued, running, done (a report exists), failed (retries used up)")
    cause: str | None = Field(None, description="the named cause when done: `none` (the model explains the run), "
                              "`unexplained`, or a fault such as `support_anisotropy`, `preload`, `looseness`")
    gain: float | None = Field(None, description="held-out error reduction of the named cause [-], 0..1")
    report_id: int | None = Field(None, description="id of the stored report (GET /runs/{id}/diagnosis)")
    finished_at: datetime | None = Field(None, description="when the job finished (UTC)")
    attempts: int = Field(0, description="times the job was started (a restart after a crash is another attempt)")
    error: str | None = Field(None, description="why the last attempt failed, when it did")


class RunOut(_Out):
    """One transient of one machine, with its diagnosis status."""

    id: int = Field(description="store id of the run")
    machine_id: int
    site: str
    machine: str
    run_key: str = Field(description="the edge's run_id")
    state: str = Field(description="startup or coastdown")
    t_start: datetime = Field(description="start of the first window of the run (UTC)")
    t_end: datetime = Field(description="end of the last window so far (UTC)")
    t_start_ns: int = Field(description="t_start as UTC ns since the epoch (the store's key)")
    t_end_ns: int
    duration_s: float = Field(description="t_end - t_start [s]")
    rpm_min: float = Field(description="lowest window speed of the run [rpm]")
    rpm_max: float = Field(description="highest window speed of the run [rpm]")
    closed: bool = Field(description="the run is over (a later window of another run or state, or silence)")
    n_windows: int = Field(description="stored windows of the run whose samples are archived (what a diagnosis "
                           "reads); 0 once retention pruned them")
    diagnosis: RunDiagnosis


class RunPage(_Out):
    items: list[RunOut] = Field(description="newest run first")
    next_cursor: str | None = Field(description="pass as `cursor` for the next (older) page; null on the last page")


class DiagnosisOut(_Out):
    """One stored diagnosis of a run: what the streams carry and the fleet query lists."""

    id: int = Field(description="report id; strictly increasing in commit order: the SSE id / Last-Event-ID cursor")
    machine_id: int
    site: str
    machine: str
    run_id: int | None = Field(description="store id of the diagnosed run")
    run_key: str | None = Field(description="the edge's run_id of that run")
    cause: str | None = Field(description="`none`, `unexplained` or the named fault")
    gain: float | None = Field(description="held-out error reduction of the cause [-]")
    summary: str = Field(description="one line a person can read")
    created_at: datetime = Field(description="when the report was stored (UTC)")
    model_version: int | None = Field(None, description="version of the machine's model the run was diagnosed against")
    reference_run_id: int | None = Field(None, description="healthy reference run the calibration was frozen on")


class MachineDiagnosis(_Out):
    """A machine with its last diagnosis (null fields when it has none yet)."""

    machine_id: int
    site: str
    machine: str
    type: str | None = None
    last: DiagnosisOut | None = Field(description="the newest stored run diagnosis of the machine, or null")


class MachineDiagnosisList(_Out):
    items: list[MachineDiagnosis] = Field(description="ordered by site and machine name")


DiagnosisBody = dict[str, Any]
"""The stored report body: exactly the JSON ``polewatch diagnose --measured`` writes (``cause``, ``gain``,
``explanation``, ``residuals_nominal``, ``calibration``, ``candidates``, ``info``) plus ``curves`` (per
speed band: ``speed_rpm`` and ``measured`` / ``model`` / ``candidate`` with ``amp_1x_m``, ``phase_1x_deg``,
``f1_hz``, ``zeta1``; NaN as null) and ``job`` (``run_id``, ``model_version``, ``reference_run_id``)."""
