"""The store's one time codec and one cursor codec, against datetime arithmetic done another way."""
from __future__ import annotations

from datetime import UTC, datetime, timedelta, timezone

import pytest

from service.store.paging import (
    MAX_PAGE,
    check_limit,
    decode_bucket_cursor,
    decode_cursor,
    encode_bucket_cursor,
    encode_cursor,
)
from service.store.times import NS_MAX, NS_MIN, ns_to_datetime, to_ns


@pytest.mark.parametrize("t_ns", [0, 1, 999, 1_000, 1_800_000_000_123_456_789, -1, -1_500_000_001, 2**62])
def test_ns_to_datetime_truncates_to_the_microsecond(t_ns: int) -> None:
    expect = datetime(1970, 1, 1, tzinfo=UTC) + timedelta(microseconds=t_ns // 1000)
    assert ns_to_datetime(t_ns) == expect
    assert to_ns(ns_to_datetime(t_ns)) == t_ns // 1000 * 1000


def test_to_ns_offsets_naive_and_clamping() -> None:
    t = datetime(2027, 1, 15, 10, 0, 0, 123456, tzinfo=timezone(timedelta(hours=2)))  # 08:00Z
    assert to_ns(t) == 1_800_000_000_123_456_000
    naive = datetime(2027, 1, 15, 8, 0, 0, 123456)
    with pytest.raises(ValueError, match="naive"):
        to_ns(naive)
    assert to_ns(naive, assume_utc=True) == 1_800_000_000_123_456_000
    assert to_ns(datetime(9999, 1, 1, tzinfo=UTC)) == NS_MAX  # beyond BIGINT: no bound
    assert to_ns(datetime(1, 1, 1, tzinfo=UTC)) == NS_MIN
    assert to_ns(None) is None and to_ns(17) == 17
    with pytest.raises(TypeError):
        to_ns("2027-01-15")  # type: ignore[arg-type]


def test_cursors_round_trip_and_refuse_garbage() -> None:
    assert decode_cursor(encode_cursor(1_800_000_000_000_000_000, 42)) == (1_800_000_000_000_000_000, 42)
    assert decode_bucket_cursor(encode_bucket_cursor(-3)) == -3
    for bad in ("garbage", "1.2.3", "", "b12", None):
        with pytest.raises(ValueError, match="bad cursor"):
            decode_cursor(bad)  # type: ignore[arg-type]
    for bad in ("12", "bx", "", "1.2", None):
        with pytest.raises(ValueError, match="bad cursor"):
            decode_bucket_cursor(bad)  # type: ignore[arg-type]


def test_one_page_limit() -> None:
    assert check_limit(1) == 1 and check_limit(MAX_PAGE) == MAX_PAGE
    for bad in (0, MAX_PAGE + 1, 2.0, True, "10"):
        with pytest.raises(ValueError, match="limit"):
            check_limit(bad)  # type: ignore[arg-type]
