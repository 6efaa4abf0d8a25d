"""The typed binary array parameters read back on PostgreSQL as what psycopg's own list
adaptation sends (the peer), NULLs, extremes and empty arrays included."""
from __future__ import annotations

import math
import os
from datetime import UTC, datetime, timedelta, timezone

import psycopg
import pytest

from service.store import pgarrays as pa

pytestmark = pytest.mark.postgres

CASES = [
    (pa.F8, "float8", [0.0, -1.5, 1e-300, 1.7976931348623157e308, 2.0**-1074, math.pi, None, float("inf")]),
    (pa.I8, "int8", [0, -1, 2**63 - 1, -(2**63), 1_800_000_000_000_000_000, None]),
    (pa.I4, "int4", [0, -1, 2**31 - 1, -(2**31), None, 7]),
    (pa.Bool, "bool", [True, False, None, True]),
    (pa.Text, "text", ["", "x", "ünïcødé ✓", None, "a\tb\nc", "{\"q\": [1]}"]),
    (pa.Ts, "timestamptz", [datetime(2000, 1, 1, tzinfo=UTC), datetime(1999, 12, 31, 23, 59, 59, 999999,
                                                                                  tzinfo=UTC),
                            datetime(2026, 12, 14, 23, 5, 1, 123456, tzinfo=timezone(timedelta(hours=2))), None]),
]


@pytest.fixture(scope="module")
def conn():
    url = os.environ.get("POLEWATCH_TEST_PG_URL")
    if not url:
        pytest.skip("POLEWATCH_TEST_PG_URL is not set")
    with psycopg.connect(url.replace("postgresql+psycopg://", "postgresql://")) as c:
        pa.register(c)
        yield c


@pytest.mark.parametrize("cls,pgtype,values", CASES, ids=[c[1] for c in CASES])
def test_typed_array_reads_back_as_psycopg_sends_it(conn, cls, pgtype, values):
    for vals in (values, [v for v in values if v is not None], [values[0]], []):
        got = conn.execute(f"SELECT %b::{pgtype}[]", [cls(vals)]).fetchone()[0]
        peer = conn.execute(f"SELECT %s::{pgtype}[]", [vals]).fetchone()[0] if vals else []
        assert got == peer == vals


def test_unnest_of_several_typed_arrays_gives_the_rows(conn):
    rows = conn.execute("SELECT * FROM unnest(%b::int4[], %b::text[], %b::float8[]) WITH ORDINALITY",
                        [pa.I4([3, 1, None]), pa.Text(["a", None, "c"]), pa.F8([0.5, 1.5, None])]).fetchall()
    assert rows == [(3, "a", 0.5, 1), (1, None, 1.5, 2), (None, "c", None, 3)]


def test_naive_datetimes_are_refused(conn):
    with pytest.raises(Exception, match="naive"):
        conn.execute("SELECT %b::timestamptz[]", [pa.Ts([datetime(2027, 1, 1)])])
    conn.rollback()
