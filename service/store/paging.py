"""The one page limit and the one cursor codec of the store's keyset pages.

Raw pole pages are ordered by (t_ns, id) and continue after the cursor ``"<t_ns>.<id>"``;
downsampled pages hold whole time buckets and continue after ``"b<bucket>"``. Cursors are opaque to
clients: they pass back the ``next_cursor`` of the previous page. Bad ones raise ``ValueError``.
"""
from __future__ import annotations

MAX_PAGE = 10_000
"""Largest page any reader hands out (rows)."""

_HINT = "pass back a next_cursor returned by a previous page"


def check_limit(limit: int) -> int:
    """``limit`` if it is an integer in 1..MAX_PAGE, else ValueError."""
    if not isinstance(limit, int) or isinstance(limit, bool) or not 1 <= limit <= MAX_PAGE:
        raise ValueError(f"limit must be an integer in 1..{MAX_PAGE}, got {limit!r}")
    return limit


def encode_cursor(t_ns: int, row_id: int) -> str:
    return f"{t_ns}.{row_id}"


def decode_cursor(cursor: str) -> tuple[int, int]:
    """``"<t_ns>.<id>"`` -> (t_ns, id)."""
    try:
        t_s, id_s = cursor.split(".")
        return int(t_s), int(id_s)
    except (AttributeError, ValueError):
        raise ValueError(f"bad cursor {cursor!r}: {_HINT}") from None


def encode_bucket_cursor(bucket: int) -> str:
    return f"b{bucket}"


def decode_bucket_cursor(cursor: str) -> int:
    """``"b<bucket>"`` -> bucket."""
    try:
        if not cursor.startswith("b"):
            raise ValueError
        return int(cursor[1:])
    except (AttributeError, ValueError):
        raise ValueError(f"bad cursor {cursor!r}: {_HINT}") from None
