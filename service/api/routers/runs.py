"""Runs (startups, coastdowns) with their diagnosis status, a run's diagnosis report, and the fleet's
last diagnosis per machine (issue #16). Read-only, viewer role."""
from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query
from fastapi.responses import JSONResponse

from schemas.runs import DiagnosisStatus, MachineDiagnosisList, RunOut, RunPage
from service.api.auth import Viewer
from service.api.deps import API_PREFIX, IdPath, SessionDep, not_found
from service.api.pages import Cursor, bad_request
from service.store.machines import get_machine
from service.store.runs import NoDiagnosis, get_run, last_diagnoses, run_page, run_report

router = APIRouter(prefix=API_PREFIX, tags=["runs"])

CauseQuery = Annotated[str | None, Query(max_length=128, description="only this cause, e.g. `none`, `unexplained`, "
                                         "`support_anisotropy`, `preload`, `looseness`")]
NO_RUN = {404: {"description": "no such run"}}


@router.get("/machines/{machine_id}/runs", response_model=RunPage, responses={404: {"description": "no such machine"},
                                                                             400: {"description": "bad cursor"}},
            summary="Runs of a machine, newest first, each with its speed range and diagnosis status and cause",
            description="Keyset pages: pass `next_cursor` back as `cursor` for the next, older page. "
            "`diagnosis.status` is `none` until the run is closed and queued, then `queued`, `running`, and "
            "`done` (with `cause`, `gain` and `report_id`) or `failed` (with `error`). Poll this, or follow "
            "GET /stream/diagnoses, to learn of new diagnoses.")
def list_runs(
    machine_id: IdPath, session: SessionDep, _: Viewer,
    limit: Annotated[int, Query(ge=1, le=1000, description="runs per page at most")] = 100,
    cursor: Cursor = None,
    status: Annotated[DiagnosisStatus | None, Query(description="only runs whose diagnosis is in this status")] = None,
    cause: CauseQuery = None,
) -> RunPage:
    if get_machine(session, machine_id) is None:
        raise not_found(f"machine {machine_id}")
    with bad_request():
        return run_page(session, machine_id, limit=limit, cursor=cursor, status=status, cause=cause)


@router.get("/runs/{run_id}", response_model=RunOut, responses=NO_RUN, summary="One run with its diagnosis status",
            description="The same object as an item of GET /machines/{machine_id}/runs. A SCADA poll of a run "
            "being diagnosed reads `diagnosis.status` until it is `done` or `failed`.")
def get_one_run(run_id: IdPath, session: SessionDep, _: Viewer) -> RunOut:
    run = get_run(session, run_id)
    if run is None:
        raise not_found(f"run {run_id}")
    return run


@router.get(
    "/runs/{run_id}/diagnosis", response_model=dict[str, Any],
    summary="The diagnosis report of a run: the same JSON as `polewatch diagnose --measured`, plus curves and job",
    description="Keys: `cause` (`none` when the calibrated model explains the run, `unexplained`, or the named "
    "fault), `gain` (held-out error reduction of that cause, 0..1), `explanation` (a sentence for people), "
    "`residuals_nominal`, `calibration` (the baseline fit: stiffness scale, damping, unbalance, runout, noise), "
    "`candidates` (every catalog cause with its fitted parameters and held-out gain), `info` (record length, "
    "bands, decimation, gaps); `curves` for plots, per speed band: `speed_rpm` and `measured` / `model` / "
    "`candidate` with `amp_1x_m` [m], `phase_1x_deg` [deg], `f1_hz` [Hz], `zeta1` [-] (null where undefined); "
    "`job`: `run_id`, `model_version`, `reference_run_id`. The `X-Report-Id` header carries the report id.",
    responses={404: {"description": "no such run, or the run has no diagnosis yet: `detail` names the job's "
                     "status (no job, queued, running, failed with its error)"}},
)
def get_diagnosis(run_id: IdPath, session: SessionDep, _: Viewer) -> JSONResponse:
    try:
        rep = run_report(session, run_id)
    except NoDiagnosis as e:
        return JSONResponse({"detail": str(e), "status": e.status.value}, status_code=404)
    except LookupError as e:
        raise not_found(f"run {run_id}") from e
    return JSONResponse(rep.body, headers={"X-Report-Id": str(rep.report_id)})


@router.get("/fleet/diagnoses", response_model=MachineDiagnosisList, tags=["fleet"],
            summary="Machines with their last diagnosis; `cause=X`: only machines whose last diagnosis is X",
            description="The last diagnosis of a machine is the newest stored report of one of its runs. Without "
            "`cause` every machine is listed (`last` null when none of its runs is diagnosed yet); with "
            "`cause=none` the machines whose last run the model explained; with `cause=preload` those whose "
            "last run was named a preload, and so on.")
def fleet_diagnoses(
    session: SessionDep, _: Viewer, cause: CauseQuery = None,
    site: Annotated[str | None, Query(max_length=64, description="only this site")] = None,
    machine_type: Annotated[str | None, Query(max_length=64, description="only this machine type")] = None,
) -> MachineDiagnosisList:
    return MachineDiagnosisList(items=last_diagnoses(session, cause=cause, site=site, machine_type=machine_type))
