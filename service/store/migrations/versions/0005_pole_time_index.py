"""Pole indexes for the rollup era: ordered (t_ns, id) for fleet pages, no damping index

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-14

Fleet pages are keyset pages over (t_ns, id). With only a BRIN index on t_ns, the first page of
the last hour read the whole hour (~6e4 rows at 10^7) to sort it; a btree on (t_ns, id) reads the
page in order and stops (PostgreSQL; SQLite's t_ns index already ends in the rowid). The BRIN index
is then redundant and goes.

``machines_zeta_below`` now finds candidate (machine, point, hour)s in ``pole_hourly`` (its
``zeta_min``) and reads only those hours of the poles through the (machine, point, t) index, so
the (mode, zeta, t) index, the costliest one to maintain on ingest (random insert positions), goes
too.
"""
from __future__ import annotations

from alembic import op

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.execute("DROP INDEX IF EXISTS ix_poles_mode_zeta_t")
    if op.get_bind().dialect.name != "postgresql":
        return
    op.execute("CREATE INDEX ix_poles_t_id ON poles (t_ns, id)")
    op.execute("DROP INDEX IF EXISTS ix_poles_t")


def downgrade() -> None:
    if op.get_bind().dialect.name == "postgresql":
        op.execute("CREATE INDEX ix_poles_t ON poles USING brin (t_ns)")
        op.execute("DROP INDEX IF EXISTS ix_poles_t_id")
        op.execute("CREATE INDEX ix_poles_mode_zeta_t ON poles (mode, zeta, t_ns) INCLUDE (machine_id, ok)")
    else:
        op.execute("CREATE INDEX ix_poles_mode_zeta_t ON poles (mode, zeta, t_ns)")
