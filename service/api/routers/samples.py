"""The archived samples of a run as a file (issue #16): ``GET /api/v1/runs/{run_id}/samples``, in the
``polewatch identify`` / ``polewatch diagnose --measured`` input format (t [s], x, y [m], key, angle
[rad]; gaps NaN), Parquet or CSV. Viewer role."""
from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, Response
from sqlalchemy import select

from schemas.archive import MEDIA_TYPES, SampleFormat
from service.api.auth import Viewer
from service.api.deps import API_PREFIX, IdPath, SessionDep
from service.store import models as m
from service.store.archive import run_record
from service.store.archive_export import record_csv, record_parquet

router = APIRouter(prefix=API_PREFIX, tags=["runs"])

_FILE = {"content": {MEDIA_TYPES[SampleFormat.parquet]: {"schema": {"type": "string", "format": "binary"}},
                     MEDIA_TYPES[SampleFormat.csv]: {"schema": {"type": "string"}}},
         "description": "the run's record: columns t [s], x, y [m], key (keyphasor pulses 0/1), angle [rad]; "
                        "NaN where the run has a gap (a window not archived)"}


@router.get("/runs/{run_id}/samples", summary="Archived samples of a run (identify / diagnose input format)",
            response_class=Response,
            responses={200: _FILE, 404: {"description": "no such run, or no archived samples of it (or of that point)"},
                       422: {"description": "the run's windows cannot make one record (e.g. mixed sampling rates)"}})
def run_samples(
    run_id: IdPath, session: SessionDep, _: Viewer,
    format: Annotated[SampleFormat, Query(description="file format")] = SampleFormat.parquet,
    point: Annotated[str | None, Query(max_length=64, description="point name (default: the point with the most "
                                                                  "archived windows of the run)")] = None,
) -> Response:
    if session.scalar(select(m.Run.id).where(m.Run.id == run_id)) is None:
        raise HTTPException(404, f"run {run_id} not found")
    try:
        rec = run_record(session, run_id, point)
    except LookupError as exc:
        raise HTTPException(404, str(exc).strip("'\"")) from None
    except ValueError as exc:
        raise HTTPException(422, str(exc)) from None
    body = record_parquet(rec) if format is SampleFormat.parquet else record_csv(rec)
    name = f"run-{run_id}-{rec.point}.{format.value}"
    return Response(body, media_type=MEDIA_TYPES[format],
                    headers={"Content-Disposition": f'attachment; filename="{name}"',
                             "X-Sample-Rate-Hz": repr(rec.fs), "X-T0-Ns": str(rec.t0_ns)})
