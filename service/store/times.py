"""The one time codec: UTC nanoseconds since the epoch (the wire's and the store's unit) <->
timezone-aware datetimes (what the API and the alarm rows carry).

Integer arithmetic throughout (no float seconds), so microseconds survive both ways exactly.
"""
from __future__ import annotations

from datetime import UTC, datetime

NS = 1_000_000_000
EPOCH = datetime(1970, 1, 1, tzinfo=UTC)
# BIGINT columns: a time beyond 2262 (or before 1677) means "no bound" on that side.
NS_MIN, NS_MAX = -(2**63), 2**63 - 1


def ns_to_datetime(t_ns: int) -> datetime:
    """UTC nanoseconds -> aware UTC datetime (truncated to the microsecond)."""
    return datetime.fromtimestamp(t_ns // NS, UTC).replace(microsecond=(t_ns % NS) // 1000)


def to_ns(t: datetime | int | None, *, assume_utc: bool = False) -> int | None:
    """Aware datetime or integer nanoseconds -> integer UTC nanoseconds, clamped to BIGINT
    (None passes). A naive datetime is refused, unless ``assume_utc`` (query strings without an
    offset are read as UTC at the API's edge)."""
    if t is None or isinstance(t, int):
        return t
    if not isinstance(t, datetime):
        raise TypeError(f"time must be a datetime or integer nanoseconds, got {type(t).__name__}")
    if t.tzinfo is None:
        if not assume_utc:
            raise ValueError(f"naive datetime {t!r}: give times in UTC with a timezone")
        t = t.replace(tzinfo=UTC)
    delta = t - EPOCH
    ns = (delta.days * 86_400 + delta.seconds) * NS + delta.microseconds * 1000
    return max(NS_MIN, min(NS_MAX, ns))
