"""Pole history of one machine: time and speed ranges, modes, optional downsampling, keyset pages."""
from __future__ import annotations

from datetime import datetime
from typing import Annotated

from fastapi import APIRouter, Query

from schemas.api import PoleHistory, PoleRow
from service.api.auth import Viewer
from service.api.deps import API_PREFIX, IdPath, ModeItem, SessionDep, not_found
from service.api.pages import Bucket, Cursor, Limit, query_ns, read_page
from service.store.machines import machine_names
from service.store.queries import PoleFilter

router = APIRouter(prefix=API_PREFIX, tags=["poles"])


@router.get("/machines/{machine_id}/poles", response_model=PoleHistory, summary="Pole history of one machine",
            responses={404: {"description": "no such machine"}, 400: {"description": "bad range or cursor"}})
def machine_poles(
    machine_id: IdPath, session: SessionDep, _: Viewer,
    start: Annotated[datetime | None, Query(description="from this time (UTC, inclusive)")] = None,
    end: Annotated[datetime | None, Query(description="until this time (UTC, exclusive)")] = None,
    speed_min_rpm: Annotated[float | None, Query(ge=0, allow_inf_nan=False, description="lowest shaft speed [rpm]")] = None,
    speed_max_rpm: Annotated[float | None, Query(ge=0, allow_inf_nan=False, description="highest shaft speed [rpm]")] = None,
    mode: Annotated[list[ModeItem] | None, Query(description="only these tracked modes (repeatable)")] = None,
    point: Annotated[list[str] | None, Query(description="only these points (repeatable)")] = None,
    channel: Annotated[list[str] | None, Query(description="only these channels: x, y, xy (repeatable)")] = None,
    ok_only: Annotated[bool, Query(description="skip poles of windows with quality flags")] = False,
    bucket_s: Bucket = None, limit: Limit = 1000, cursor: Cursor = None,
) -> PoleHistory:
    if not machine_names(session, [machine_id]):
        raise not_found(f"machine {machine_id}")
    f = PoleFilter(machine_ids=[machine_id], points=point, channels=channel, modes=mode, t_from=query_ns(start),
                   t_to=query_ns(end), rpm_min=speed_min_rpm, rpm_max=speed_max_rpm, ok_only=ok_only)
    rows, nxt = read_page(session, f, limit, cursor, bucket_s)
    return PoleHistory(machine_id=machine_id, bucket_s=bucket_s,
                       items=[PoleRow.model_validate(r, from_attributes=True) for r in rows], next_cursor=nxt)
