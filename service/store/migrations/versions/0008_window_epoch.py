"""Windows keyed by (point, epoch, seq): the edge's incarnation (issue #18)

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-18

An edge restarted with a new store-and-forward buffer file numbers its windows from seq 0 again;
keyed by (point, seq), its new windows were taken for duplicates of old ones and dropped. Every
frame now carries the buffer's random ``epoch`` and the unique key is (point_id, epoch, seq).
Windows stored before this revision get epoch 0, which is also what frames without an epoch
carry, so nothing stored is lost and old edges keep working. Seqs no longer order a point's windows
across incarnations, so the latest window of a point is its highest id: index (point_id, id).
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0008"
down_revision = "0007"
branch_labels = None
depends_on = None


def upgrade() -> None:
    # batch mode: SQLite rebuilds the table (it cannot drop a constraint in place); PostgreSQL alters
    with op.batch_alter_table("windows") as batch:
        batch.add_column(sa.Column("epoch", sa.BigInteger(), nullable=False, server_default="0"))
        batch.drop_constraint("uq_windows_point_seq", type_="unique")
        batch.create_unique_constraint("uq_windows_point_epoch_seq", ["point_id", "epoch", "seq"])
    op.create_index("ix_windows_point_id", "windows", ["point_id", "id"])


def downgrade() -> None:
    # (point, seq) can be unique again only if no point has windows of two incarnations with one
    # seq; deleting some would lose data, so refuse and say why
    clash = op.get_bind().execute(sa.text(
        "SELECT COUNT(*) FROM windows w JOIN windows o ON o.point_id = w.point_id AND o.seq = w.seq "
        "AND o.id < w.id")).scalar_one()
    if clash:
        raise RuntimeError(f"cannot downgrade below 0008: {clash} window(s) share a (point, seq) with a window of "
                           "another edge incarnation; (point, seq) would no longer be unique")
    op.drop_index("ix_windows_point_id", table_name="windows")
    with op.batch_alter_table("windows") as batch:
        batch.drop_constraint("uq_windows_point_epoch_seq", type_="unique")
        batch.create_unique_constraint("uq_windows_point_seq", ["point_id", "seq"])
        batch.drop_column("epoch")
