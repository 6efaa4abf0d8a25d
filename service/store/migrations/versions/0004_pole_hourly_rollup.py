"""Hourly pole rollup

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-14

``pole_hourly`` holds, per (machine, point, channel, mode, ok, UTC hour), the count, sum, sum of
squares, min and max of f [Hz] and zeta [-] and the last pole time. It is maintained on ingest
(``repository.insert_pole_rows``, only for the poles of new windows, so the (point, seq) rule keeps
it idempotent) and lets ``pole_trend`` and ``fleet_summary`` read whole hours from it instead of
aggregating every pole: a machine's week is ~1300 rollup rows instead of 10^5 poles. Filled here
from the poles already stored.
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None

HOUR_NS = 3_600_000_000_000

FILL = f"""
INSERT INTO pole_hourly (machine_id, point_id, channel, mode, ok, hour, n, f_sum, f_sq, f_min, f_max,
                         zeta_sum, zeta_sq, zeta_min, zeta_max, t_max_ns)
SELECT machine_id, point_id, channel, mode, ok, t_ns / {HOUR_NS}, COUNT(*), SUM(f_hz), SUM(f_hz * f_hz),
       MIN(f_hz), MAX(f_hz), SUM(zeta), SUM(zeta * zeta), MIN(zeta), MAX(zeta), MAX(t_ns)
FROM poles GROUP BY machine_id, point_id, channel, mode, ok, t_ns / {HOUR_NS}
"""


def upgrade() -> None:
    op.create_table(
        "pole_hourly",
        sa.Column("machine_id", sa.Integer(), nullable=False),
        sa.Column("point_id", sa.Integer(), nullable=False),
        sa.Column("channel", sa.String(length=16), nullable=False),
        sa.Column("mode", sa.Integer(), nullable=False),
        sa.Column("ok", sa.Boolean(), nullable=False),
        sa.Column("hour", sa.BigInteger(), nullable=False),
        sa.Column("n", sa.BigInteger(), nullable=False),
        sa.Column("f_sum", sa.Float(), nullable=False),
        sa.Column("f_sq", sa.Float(), nullable=False),
        sa.Column("f_min", sa.Float(), nullable=False),
        sa.Column("f_max", sa.Float(), nullable=False),
        sa.Column("zeta_sum", sa.Float(), nullable=False),
        sa.Column("zeta_sq", sa.Float(), nullable=False),
        sa.Column("zeta_min", sa.Float(), nullable=False),
        sa.Column("zeta_max", sa.Float(), nullable=False),
        sa.Column("t_max_ns", sa.BigInteger(), nullable=False),
        sa.PrimaryKeyConstraint("machine_id", "hour", "point_id", "channel", "mode", "ok", name="pk_pole_hourly"),
    )
    op.create_index("ix_pole_hourly_hour", "pole_hourly", ["hour"])
    op.execute(FILL)


def downgrade() -> None:
    op.drop_index("ix_pole_hourly_hour", table_name="pole_hourly")
    op.drop_table("pole_hourly")
