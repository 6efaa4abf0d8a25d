"""Pole history of one machine: time and speed ranges, modes, optional downsampling, keyset pages."""
from __future__ import annotations

from datetime import datetime
from typing import Annotated

from fastapi import APIRouter, HTTPException, Query

from schemas.api import PoleHistory, PoleRow
from service.api import queries
from service.api.auth import Viewer
from service.api.deps import API_PREFIX, IdPath, ModeItem, SessionDep, not_found

router = APIRouter(prefix=API_PREFIX, tags=["poles"])

MAX_LIMIT = 10_000


def parse_cursor(cursor: str | None, bucketed: bool) -> tuple[int, int] | int | None:
    """Raw pages: 't_ns.id'; downsampled pages: 'b<bucket>'. 400 on anything else."""
    if cursor is None:
        return None
    try:
        if bucketed:
            if not cursor.startswith("b"):
                raise ValueError
            return int(cursor[1:])
        t, i = cursor.split(".")
        return int(t), int(i)
    except ValueError:
        raise HTTPException(400, f"bad cursor {cursor!r}: pass back the next_cursor of the previous page") from None


def check_ranges(**pairs: tuple[float | None, float | None]) -> None:
    for name, (lo, hi) in pairs.items():
        if lo is not None and hi is not None and lo > hi:
            raise HTTPException(400, f"{name}: lower bound {lo} is above upper bound {hi}")


def row_out(r, bucketed: bool) -> dict:
    if bucketed:
        return dict(t=queries.ns_to_dt(r.t_ns), t_ns=r.t_ns, point=r.point, channel=r.channel, mode=r.mode,
                    f_hz=r.f_hz, zeta=r.zeta, f_sd=r.f_sd, zeta_sd=r.zeta_sd, speed_rpm=r.speed_rpm,
                    harmonic=r.harmonic, ok=bool(r.ok), n=r.n, site=r.site, machine=r.machine,
                    machine_id=r.machine_id, machine_type=r.machine_type)
    p = r.Pole
    return dict(t=queries.ns_to_dt(p.t_ns), t_ns=p.t_ns, point=r.point, channel=p.channel, mode=p.mode, f_hz=p.f_hz,
                zeta=p.zeta, f_sd=p.f_sd, zeta_sd=p.zeta_sd, speed_rpm=p.speed_rpm, harmonic=p.harmonic, ok=p.ok,
                n=1, site=r.site, machine=r.machine, machine_id=p.machine_id, machine_type=r.machine_type)


def fetch_page(session, q: queries.PoleQuery, limit: int, cursor: str | None, bucket_s: float | None):
    """(rows as dicts, next_cursor) for raw or downsampled pole rows."""
    if bucket_s is None:
        after = parse_cursor(cursor, False)
        rows = queries.pole_rows(session, q, limit + 1, after)
        more = len(rows) > limit
        rows = rows[:limit]
        nxt = f"{rows[-1].Pole.t_ns}.{rows[-1].Pole.id}" if more else None
        return [row_out(r, False) for r in rows], nxt
    bucket_ns = int(round(bucket_s * 1e9))
    after_b = parse_cursor(cursor, True)
    rows = queries.pole_buckets(session, q, bucket_ns, limit + 1, after_b)
    nxt = None
    if len(rows) > limit:
        # A page holds whole buckets: drop the bucket the limit cut through.
        cut = rows[limit].bucket
        rows = [r for r in rows[:limit] if r.bucket != cut]
        if not rows:
            raise HTTPException(400, f"one {bucket_s} s bucket holds more than {limit} series: raise limit, "
                                "narrow the query or use a smaller bucket")
        nxt = f"b{rows[-1].bucket}"
    return [row_out(r, True) for r in rows], nxt


@router.get("/machines/{machine_id}/poles", response_model=PoleHistory, summary="Pole history of one machine",
            responses={404: {"description": "no such machine"}, 400: {"description": "bad range or cursor"}})
def machine_poles(
    machine_id: IdPath, session: SessionDep, _: Viewer,
    start: Annotated[datetime | None, Query(description="from this time (UTC, inclusive)")] = None,
    end: Annotated[datetime | None, Query(description="until this time (UTC, exclusive)")] = None,
    speed_min_rpm: Annotated[float | None, Query(ge=0, description="lowest shaft speed [rpm]")] = None,
    speed_max_rpm: Annotated[float | None, Query(ge=0, description="highest shaft speed [rpm]")] = None,
    mode: Annotated[list[ModeItem] | None, Query(description="only these tracked modes (repeatable)")] = None,
    point: Annotated[list[str] | None, Query(description="only these points (repeatable)")] = None,
    channel: Annotated[list[str] | None, Query(description="only these channels: x, y, xy (repeatable)")] = None,
    ok_only: Annotated[bool, Query(description="skip poles of windows with quality flags")] = False,
    bucket_s: Annotated[float | None, Query(ge=0.001, le=365 * 86400, description="downsample: mean per bucket of this many seconds")] = None,
    limit: Annotated[int, Query(ge=1, le=MAX_LIMIT)] = 1000,
    cursor: Annotated[str | None, Query(max_length=64, description="next_cursor of the previous page")] = None,
) -> PoleHistory:
    if queries.machine(session, machine_id) is None:
        raise not_found(f"machine {machine_id}")
    t_from, t_to = queries.opt_ns(start), queries.opt_ns(end)
    check_ranges(time=(t_from, t_to), speed=(speed_min_rpm, speed_max_rpm))
    q = queries.PoleQuery(
        machine_ids=[machine_id], points=point, channels=channel, modes=mode, t_from_ns=t_from, t_to_ns=t_to,
        speed_min_rpm=speed_min_rpm, speed_max_rpm=speed_max_rpm, ok_only=ok_only,
    )
    rows, nxt = fetch_page(session, q, limit, cursor, bucket_s)
    return PoleHistory(machine_id=machine_id, bucket_s=bucket_s, items=[PoleRow(**r) for r in rows], next_cursor=nxt)
