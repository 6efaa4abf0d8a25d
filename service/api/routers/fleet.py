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
from service.api.auth import Viewer
from service.api.db import get_database
from service.api.deps import API_PREFIX, IdItem, ModeItem, SessionDep
from service.api.pages import Bucket, Cursor, Limit, bad_request, query_ns, read_page
from service.store.aggregates import fleet_aggregates as store_fleet_aggregates
from service.store.queries import PoleFilter
from service.store.times import ns_to_datetime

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
    f_min_hz: Annotated[float | None, Query(allow_inf_nan=False, description="lowest natural frequency [Hz]")] = None
    f_max_hz: Annotated[float | None, Query(allow_inf_nan=False, description="highest natural frequency [Hz]")] = None
    zeta_min: Annotated[float | None, Query(allow_inf_nan=False, description="lowest damping ratio [-]")] = None
    zeta_max: Annotated[float | None, Query(allow_inf_nan=False, description="highest damping ratio [-]")] = None
    speed_min_rpm: Annotated[float | None, Query(ge=0, allow_inf_nan=False, description="lowest shaft speed [rpm]")] = None
    speed_max_rpm: Annotated[float | None, Query(ge=0, allow_inf_nan=False, description="highest shaft speed [rpm]")] = None
    ok_only: Annotated[bool, Query(description="skip poles of windows with quality flags")] = False

    def query(self) -> PoleFilter:
        f = PoleFilter(
            machine_ids=self.machine_id or None, site=self.site, machine_type=self.machine_type, channels=self.channel,
            modes=self.mode, t_from=query_ns(self.start), t_to=query_ns(self.end), rpm_min=self.speed_min_rpm,
            rpm_max=self.speed_max_rpm, f_min_hz=self.f_min_hz, f_max_hz=self.f_max_hz, zeta_min=self.zeta_min,
            zeta_max=self.zeta_max, ok_only=self.ok_only)
        with bad_request():
            f.span()  # upside-down ranges: 400 before anything is read
        return f


Filter = Annotated[FleetFilter, Depends()]


@router.get("/fleet/poles", response_model=FleetPoleList, summary="Pole rows across the fleet, keyset-paginated",
            responses={400: {"description": "bad range or cursor"}})
def fleet_poles(f: Filter, session: SessionDep, _: Viewer, bucket_s: Bucket = None, limit: Limit = 1000,
                cursor: Cursor = None) -> FleetPoleList:
    rows, nxt = read_page(session, f.query(), limit, cursor, bucket_s)
    return FleetPoleList(items=[FleetPoleRow.model_validate(r, from_attributes=True) for r in rows], next_cursor=nxt)


@router.get("/fleet/aggregates", response_model=FleetAggregateList,
            summary="Per machine and mode: count, mean/min/max of f and zeta, first and last time",
            description="Whole UTC hours come from the store's hourly rollup and the partial hours at either end "
            "from the poles, unless a speed, f or zeta range is given (then every matching pole is read).")
def fleet_aggregates(f: Filter, session: SessionDep, _: Viewer, limit: Limit = 1000) -> FleetAggregateList:
    with bad_request():
        rows = store_fleet_aggregates(session, f.query())[:limit]
    return FleetAggregateList(items=[
        FleetAggregate(site=r.site, machine=r.machine, machine_id=r.machine_id, machine_type=r.machine_type, mode=r.mode,
                       n=r.n, f_mean_hz=r.f_hz_mean, f_min_hz=r.f_hz_min, f_max_hz=r.f_hz_max, zeta_mean=r.zeta_mean,
                       zeta_min=r.zeta_min, zeta_max=r.zeta_max, t_first=ns_to_datetime(r.first_t_ns),
                       t_last=ns_to_datetime(r.last_t_ns))
        for r in rows])


class ExportFormat(str, Enum):
    csv = "csv"
    parquet = "parquet"


def _pages(request: Request, q: PoleFilter, bucket_s: float | None, max_rows: int):
    """Row dicts (the export columns) page by page, each page in its own short session."""
    db = get_database(request)
    cursor, left = None, max_rows
    while left > 0:
        with db.session() as s:
            rows, cursor = read_page(s, q, min(EXPORT_PAGE, left), cursor, bucket_s)
        left -= len(rows)
        yield [{c: getattr(r, c) for c in EXPORT_COLUMNS} for r in rows]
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
