"""Query parameters and page reading shared by the pole routers (machine history, fleet, export):
one page limit (``service.store.paging.MAX_PAGE``), one cursor codec (the store's), store
``ValueError``s (bad range, bad cursor, a bucket too big for the page) answered as 400."""
from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from datetime import datetime
from typing import Annotated

from fastapi import HTTPException, Query
from sqlalchemy.orm import Session

from service.store.paging import MAX_PAGE
from service.store.queries import PoleFilter, bucket_page, pole_page
from service.store.times import to_ns

Limit = Annotated[int, Query(ge=1, le=MAX_PAGE, description="rows per page at most")]
Cursor = Annotated[str | None, Query(max_length=64, description="next_cursor of the previous page")]
Bucket = Annotated[float | None, Query(ge=0.001, le=365 * 86400,
                                       description="downsample: mean per bucket of this many seconds")]


def query_ns(t: datetime | None) -> int | None:
    """A query-string time as UTC ns (no offset given: UTC)."""
    return to_ns(t, assume_utc=True)


@contextmanager
def bad_request() -> Iterator[None]:
    """The store's ValueError (bad range, cursor, limit) as a 400 naming the problem."""
    try:
        yield
    except ValueError as e:
        raise HTTPException(400, str(e)) from None


def read_page(session: Session, f: PoleFilter, limit: int, cursor: str | None, bucket_s: float | None):
    """(records, next_cursor): raw poles, or bucket means when ``bucket_s`` is given."""
    with bad_request():
        if bucket_s is None:
            page = pole_page(session, f, limit=limit, cursor=cursor)
        else:
            page = bucket_page(session, f, bucket_s=bucket_s, limit=limit, cursor=cursor)
    return page.items, page.next_cursor
