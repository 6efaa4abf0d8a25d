"""A machine's first-principle model at the API edge: ``PUT/GET /api/v1/machines/{id}/model``.

A machine binds a rig, either a shipped one by name (``seed-a``, ``seed-b``, ``rk4``) or a rig TOML
written by an engineer (the format of ``service/physics/rigs/seed-a.toml``), and learns a baseline
calibration from its first healthy runs (``baseline_runs``: how many, or which run ids). Every PUT
makes a new version; versions are never edited (the calibration of a version is written once, by
the diagnoser, when its baseline runs are in).
"""
from __future__ import annotations

import math
from datetime import datetime
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

SHIPPED_RIGS = ("seed-a", "seed-b", "rk4")
MAX_TOML_BYTES = 256 * 1024  # a rig file is a few KiB; this refuses an accidental upload of anything else
DEFAULT_BASELINE_RUNS = 2
DEFAULT_PROBE_ANGLES = (0.0, 90.0)  # [deg] x horizontal, y vertical
PARALLEL_MIN_DEG = 10.0  # probes closer to parallel cannot resolve x, y (noise x 1 / sin 10 deg ~ 6)


def probe_angles_problem(a1: float, a2: float) -> str | None:
    """Why two probe angles [deg] cannot resolve a machine's x, y, or None when they can (the one check
    of the API body and of ``service.diagnosis.checks.to_machine_axes``)."""
    if not (math.isfinite(a1) and math.isfinite(a2) and -360.0 <= a1 <= 360.0 and -360.0 <= a2 <= 360.0):
        return f"probe angles must be two finite angles within +-360 deg, got ({a1:g}, {a2:g})"
    if abs(math.sin(math.radians(a2 - a1))) < math.sin(math.radians(PARALLEL_MIN_DEG)):
        return (f"probes at {a1:g} and {a2:g} deg are within {PARALLEL_MIN_DEG:g} deg of parallel: "
                "x and y cannot be resolved")
    return None


class MachineModelIn(BaseModel):
    """Bind a model: exactly one of ``rig`` (a shipped rig's name) and ``rig_toml`` (a rig file's text)."""

    model_config = ConfigDict(extra="forbid")

    rig: str | None = Field(None, description=f"shipped rig: {', '.join(SHIPPED_RIGS)}")
    rig_toml: str | None = Field(None, max_length=MAX_TOML_BYTES, description="rig TOML text (SI units)")
    comment: str = Field("", max_length=2000)
    baseline_runs: int | list[int] = Field(
        DEFAULT_BASELINE_RUNS, description="baseline calibration: the first N runs diagnosed healthy (`none`) "
        "against this model (0: no baseline, every run calibrated on its own), or explicit run ids")
    reference_run_id: int | None = Field(None, ge=1, le=2_147_483_647,
                                         description="a healthy run of this machine: every diagnosis calibrates on "
                                         "it (as `polewatch diagnose --reference`)")
    probe_angles_deg: tuple[float, float] = Field(
        DEFAULT_PROBE_ANGLES, description="measuring directions of the archived x and y probes [deg from the "
        "machine's horizontal towards its vertical]: [0, 90] horizontal / vertical, [45, 135] API 670 probes at "
        "+-45 deg from the vertical (as `polewatch diagnose --probe-angles`)")

    @model_validator(mode="after")
    def _check(self) -> MachineModelIn:
        problem = probe_angles_problem(*self.probe_angles_deg)
        if problem is not None:
            raise ValueError(f"probe_angles_deg: {problem}")
        if (self.rig is None) == (self.rig_toml is None):
            raise ValueError("give exactly one of rig (a shipped rig name) and rig_toml (a rig TOML text)")
        if self.rig is not None and self.rig not in SHIPPED_RIGS:
            raise ValueError(f"rig {self.rig!r} is not a shipped rig ({', '.join(SHIPPED_RIGS)}); "
                             "upload a TOML as rig_toml instead")
        b = self.baseline_runs
        if isinstance(b, int) and not 0 <= b <= 50:
            raise ValueError(f"baseline_runs must be 0..50 runs or a list of run ids, got {b}")
        if isinstance(b, list):
            if not 1 <= len(b) <= 50 or any(not 1 <= i <= 2_147_483_647 for i in b) or len(set(b)) != len(b):
                raise ValueError("baseline_runs as run ids: 1..50 distinct positive ids")
        return self


class MachineModelOut(BaseModel):
    """One version of a machine's model."""

    id: int
    machine_id: int
    version: int
    active: bool
    rig: str = Field(description="shipped rig name, or the name given in the uploaded TOML")
    rig_toml: str | None = None
    baseline_runs: int | list[int] = Field(description="what the baseline calibration is learned from")
    calibration_status: Literal["none", "pending", "calibrated"] = Field(
        description="none: no baseline asked; pending: waiting for its healthy runs; calibrated: learned")
    calibration: dict[str, Any] | None = Field(None, description="the baseline (stiffness, damping scales, bounds)")
    calibration_runs: list[int] = Field(default_factory=list, description="runs the baseline was learned from")
    reference_run_id: int | None = None
    probe_angles_deg: tuple[float, float] = Field(DEFAULT_PROBE_ANGLES, description="the probes' measuring directions [deg]")
    created_at: datetime
    created_by: str
    comment: str


class MachineModelVersions(BaseModel):
    machine_id: int
    items: list[MachineModelOut] = Field(description="every version, newest first (the audit trail)")


class DiagnosisMessage(BaseModel):
    """A finished run diagnosis as published on ``pw/<site>/<machine>/diagnosis`` (JSON)."""

    report_id: int
    run_id: int
    run_key: str
    run_state: str = Field(description="startup or coastdown")
    machine_id: int
    site: str
    machine: str
    point: str | None
    cause: str = Field(description="a named cause, or none / unexplained")
    gain: float = Field(description="held-out gain of the verdict [-]")
    summary: str
    model_version: int | None = Field(None, description="the machine model version diagnosed against")
    t: datetime = Field(description="UTC time the diagnosis finished")
