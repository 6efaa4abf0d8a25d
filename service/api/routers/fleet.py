"""Fleet-wide pole history: filters over site, machine type, mode, f and zeta ranges and time; per-machine
aggregates; CSV and Parquet export."""
from __future__ import annotations

import csv
import io
import itertools
from dataclasses import dataclass
from datetime import datetime
from enum import Enum
from typing import Annotated

from fastapi import APIRouter, Depends, Query, Request, Response
from fastapi.responses import StreamingResponse

from schemas.api import FleetAggregate, FleetAggregateList, FleetPoleList, FleetPoleRow
from schemas.optional import require
from service.api import queries
from service.api.auth import Viewer
from service.api.db import get_database
from service.api.deps import API_PREFIX, IdItem, ModeItem, SessionDep
from service.api.routers.poles import MAX_LIMIT, check_ranges, fetch_page

router = APIRouter(prefix=API_PREFIX, tags=["fleet"])

EXPORT_COLUMNS = ["site", "machine", "machine_id", "machine_type", "point", "channel", "mode", "t", "t_ns", "f_hz",
                  "zeta", "f_sd", "zeta_sd", "speed_rpm", "harmonic", "ok", "n"]
EXPORT_PAGE = 5000


@dataclass
class FleetFilter:
    """Query parameters shared by the fleet endpoints."""

    start: Annotated[datetime, Query(description="from this time (UTC, inclusive); fleet queries are bounded in time")]
    end: Annotated[datetime | None, Query(description="until this time (UTC, exclusive)")] = None
    site: Annotated[str | None, Query(max_length=64)] = None
    machine_type: Annotated[str | None, Query(max_length=64)] = None
    machine_id: Annotated[list[IdItem] | None, Query(description="only these machines (repeatable)")] = None
    mode: Annotated[list[ModeItem] | None, Query(description="only these tracked modes (repeatable)")] = None
    channel: Annotated[list[str] | None, Query(description="only these channels (repeatable)")] = None
    f_min_hz: Annotated[float | None, Query(description="lowest natural frequency [Hz]")] = None
    f_max_hz: Annotated[float | None, Query(description="highest natural frequency [Hz]")] = None
    zeta_min: Annotated[float | None, Query(description="lowest damping ratio [-]")] = None
    zeta_max: Annotated[float | None, Query(description="highest damping ratio [-]")] = None
    speed_min_rpm: Annotated[float | None, Query(ge=0, description="lowest shaft speed [rpm]")] = None
    speed_max_rpm: Annotated[float | None, Query(ge=0, description="highest shaft speed [rpm]")] = None
    ok_only: Annotated[bool, Query(description="skip poles of windows with quality flags")] = False

    def query(self) -> queries.PoleQuery:
        t_from, t_to = queries.dt_to_ns(self.start), queries.opt_ns(self.end)
        check_ranges(time=(t_from, t_to), f=(self.f_min_hz, self.f_max_hz), zeta=(self.zeta_min, self.zeta_max),
                     speed=(self.speed_min_rpm, self.speed_max_rpm))
        return queries.PoleQuery(
            machine_ids=self.machine_id or None, site=self.site, machine_type=self.machine_type, channels=self.channel,
            modes=self.mode,
            t_from_ns=t_from, t_to_ns=t_to, speed_min_rpm=self.speed_min_rpm, speed_max_rpm=self.speed_max_rpm,
            f_min_hz=self.f_min_hz, f_max_hz=self.f_max_hz, zeta_min=self.zeta_min, zeta_max=self.zeta_max,
            ok_only=self.ok_only,
        )


Filter = Annotated[FleetFilter, Depends()]
Bucket = Annotated[float | None, Query(ge=0.001, le=365 * 86400, description="downsample: mean per bucket of this many seconds")]


@router.get("/fleet/poles", response_model=FleetPoleList, summary="Pole rows across the fleet, keyset-paginated",
            responses={400: {"description": "bad range or cursor"}})
def fleet_poles(
    f: Filter, session: SessionDep, _: Viewer, bucket_s: Bucket = None,
    limit: Annotated[int, Query(ge=1, le=MAX_LIMIT)] = 1000,
    cursor: Annotated[str | None, Query(max_length=64, description="next_cursor of the previous page")] = None,
) -> FleetPoleList:
    rows, nxt = fetch_page(session, f.query(), limit, cursor, bucket_s)
    return FleetPoleList(items=[FleetPoleRow(**r) for r in rows], next_cursor=nxt)


@router.get("/fleet/aggregates", response_model=FleetAggregateList,
            summary="Per machine and mode: count, mean/min/max of f and zeta, first and last time")
def fleet_aggregates(
    f: Filter, session: SessionDep, _: Viewer, limit: Annotated[int, Query(ge=1, le=MAX_LIMIT)] = 1000,
) -> FleetAggregateList:
    rows = queries.pole_aggregates(session, f.query(), limit)
    return FleetAggregateList(items=[
        FleetAggregate(site=r.site, machine=r.machine, machine_id=r.machine_id, machine_type=r.machine_type, mode=r.mode,
                       n=r.n, f_mean_hz=r.f_mean_hz, f_min_hz=r.f_min_hz, f_max_hz=r.f_max_hz, zeta_mean=r.zeta_mean,
                       zeta_min=r.zeta_min, zeta_max=r.zeta_max, t_first=queries.ns_to_dt(r.t_first_ns),
                       t_last=queries.ns_to_dt(r.t_last_ns))
        for r in rows])


class ExportFormat(str, Enum):
    csv = "csv"
    parquet = "parquet"


def _pages(request: Request, q: queries.PoleQuery, bucket_s: float | None, max_rows: int):
    """Row dicts page by page, each page in its own short session."""
    db = get_database(request)
    cursor, left = None, max_rows
    while left > 0:
        with db.session() as s:
            rows, cursor = fetch_page(s, q, min(EXPORT_PAGE, left), cursor, bucket_s)
        left -= len(rows)
        yield rows
        if cursor is None:
            return


@router.get(
    "/fleet/poles/export", summary="The same rows as /fleet/poles, all pages, as CSV or Parquet",
    response_class=Response,
    responses={200: {"content": {"text/csv": {}, "application/vnd.apache.parquet": {}},
                     "description": "columns: " + ", ".join(EXPORT_COLUMNS)},
               400: {"description": "bad range"}},
)
def export_poles(
    request: Request, f: Filter, _: Viewer,
    format: Annotated[ExportFormat, Query(description="csv or parquet")] = ExportFormat.csv,
    bucket_s: Bucket = None,
    max_rows: Annotated[int, Query(ge=1, le=5_000_000, description="stop after this many rows")] = 1_000_000,
) -> Response:
    q = f.query()
    # The first page is read now, so a bad request is still answered with a status code.
    pages = _pages(request, q, bucket_s, max_rows)
    first = next(pages)
    pages = itertools.chain([first], pages)
    name = f"polewatch-poles.{format.value}"
    disposition = {"Content-Disposition": f'attachment; filename="{name}"'}
    if format is ExportFormat.csv:
        def lines():
            buf = io.StringIO()
            w = csv.DictWriter(buf, EXPORT_COLUMNS, extrasaction="ignore", lineterminator="\n")
            w.writeheader()
            for rows in pages:
                for r in rows:
                    w.writerow({**r, "t": r["t"].isoformat().replace("+00:00", "Z")})
                yield buf.getvalue()
                buf.seek(0)
                buf.truncate()
            yield buf.getvalue()

        return StreamingResponse(lines(), media_type="text/csv", headers=disposition)
    pa, pq = require("pyarrow", "api"), require("pyarrow.parquet", "api")
    schema = pa.schema([
        ("site", pa.string()), ("machine", pa.string()), ("machine_id", pa.int64()), ("machine_type", pa.string()),
        ("point", pa.string()), ("channel", pa.string()), ("mode", pa.int64()), ("t", pa.timestamp("us", tz="UTC")),
        ("t_ns", pa.int64()), ("f_hz", pa.float64()), ("zeta", pa.float64()), ("f_sd", pa.float64()),
        ("zeta_sd", pa.float64()), ("speed_rpm", pa.float64()), ("harmonic", pa.int64()), ("ok", pa.bool_()),
        ("n", pa.int64()),
    ])
    sink = io.BytesIO()
    with pq.ParquetWriter(sink, schema) as writer:
        for rows in pages:
            writer.write_table(pa.Table.from_pylist(rows, schema=schema))
    return Response(sink.getvalue(), media_type="application/vnd.apache.parquet", headers=disposition)
