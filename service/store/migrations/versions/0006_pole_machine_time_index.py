"""One (machine, t, id) pole index instead of (machine, point, t)

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-14

A machine's history page is ordered by (t_ns, id) over all its points. With (machine, point, t)
the page was the merge of one ordered scan per point, each fetching a full page of heap rows of
which the merge kept about 1/points (measured at 10^7 rows: p95 160 ms, 34 ms CPU, mostly heap
fetches). (machine_id, t_ns, id) reads the page in order in one scan and fetches only the rows it
returns; INCLUDE (point_id, f_hz, zeta, mode, channel, ok) keeps trends, point filters and the
damping query's candidate hours index-only.
"""
from __future__ import annotations

from alembic import op

revision = "0006"
down_revision = "0005"
branch_labels = None
depends_on = None


def upgrade() -> None:
    if op.get_bind().dialect.name == "postgresql":
        op.execute("CREATE INDEX ix_poles_machine_t ON poles (machine_id, t_ns, id) "
                   "INCLUDE (point_id, f_hz, zeta, mode, channel, ok)")
    else:  # SQLite indexes end in the rowid (the id)
        op.execute("CREATE INDEX ix_poles_machine_t ON poles (machine_id, t_ns)")
    op.execute("DROP INDEX IF EXISTS ix_poles_machine_point_t")


def downgrade() -> None:
    if op.get_bind().dialect.name == "postgresql":
        op.execute("CREATE INDEX ix_poles_machine_point_t ON poles (machine_id, point_id, t_ns) "
                   "INCLUDE (f_hz, zeta, mode, channel, ok)")
    else:
        op.execute("CREATE INDEX ix_poles_machine_point_t ON poles (machine_id, point_id, t_ns)")
    op.execute("DROP INDEX IF EXISTS ix_poles_machine_t")
