"""Covering pole index and machine-point statistics for the partitioned pole table

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-14

With only (f_hz, zeta) included, filters on mode, channel and ok sent every query to the heap, where
one machine's rows are scattered over the whole table (measured: 22k random heap blocks for one
machine over 7 days at 10^7 rows). Including them makes trends and damping scans index-only.

A point belongs to one machine, but the planner multiplies the selectivities of machine_id and
point_id and expected ~400 rows for one point over a week where there were 20 000; it then chose
bitmap scans plus a sort (1.5 s) over an ordered index scan (10 ms). Functional-dependency
statistics per partition (new partitions get them in ``ensure_pole_partitions``) fix the estimate.
PostgreSQL only.
"""
from __future__ import annotations

from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


STATS_ON_PARTITIONS = """
DO $$
DECLARE r record;
BEGIN
  FOR r IN SELECT c.relname FROM pg_inherits i JOIN pg_class c ON c.oid = i.inhrelid
           WHERE i.inhparent = 'poles'::regclass LOOP
    EXECUTE format('CREATE STATISTICS IF NOT EXISTS %I (dependencies) ON machine_id, point_id FROM %I',
                   r.relname || '_machine_point', r.relname);
    EXECUTE format('ANALYZE %I', r.relname);
  END LOOP;
END $$;
"""


def upgrade() -> None:
    if op.get_bind().dialect.name != "postgresql":
        return
    op.execute("DROP INDEX IF EXISTS ix_poles_machine_point_t")
    op.execute("CREATE INDEX ix_poles_machine_point_t ON poles (machine_id, point_id, t_ns) "
               "INCLUDE (f_hz, zeta, mode, channel, ok)")
    op.execute(STATS_ON_PARTITIONS)


def downgrade() -> None:
    if op.get_bind().dialect.name != "postgresql":
        return
    op.execute("""
DO $$
DECLARE r record;
BEGIN
  FOR r IN SELECT c.relname FROM pg_inherits i JOIN pg_class c ON c.oid = i.inhrelid
           WHERE i.inhparent = 'poles'::regclass LOOP
    EXECUTE format('DROP STATISTICS IF EXISTS %I', r.relname || '_machine_point');
  END LOOP;
END $$;
""")
    op.execute("DROP INDEX IF EXISTS ix_poles_machine_point_t")
    op.execute("CREATE INDEX ix_poles_machine_point_t ON poles (machine_id, point_id, t_ns) INCLUDE (f_hz, zeta)")
