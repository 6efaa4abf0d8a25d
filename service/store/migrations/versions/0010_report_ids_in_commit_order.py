"""Diagnosis report ids in commit order

Revision ID: 0010
Revises: 0009
Create Date: 2026-12-18

``diagnosis_reports.id`` is the cursor of the diagnosis streams (SSE Last-Event-ID, WebSocket
``last_event_id``, issue #16): a reader polls ``id > cursor``. The diagnosers are a pool, so two
reports can be written at once; with a plain sequence writer A takes id 10, writer B takes 11 and
commits first, and a reader moves its cursor past 10, which nobody then delivers.

The same fix as migration 0003 for ``alarm_events``: on PostgreSQL a BEFORE INSERT trigger takes
each new id from the one-row table ``diagnosis_report_counter``; the row lock its UPDATE takes is
held until the writer commits, so ids become visible in increasing order. A report is one row per
diagnosed run, so serialising its writers costs nothing measurable. SQLite needs no trigger (one
writer at a time holds the database lock until commit); the counter table exists there too so both
schemas have the same tables.
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0010"
down_revision = "0009"
branch_labels = None
depends_on = None

PG_FUNCTION = """
CREATE OR REPLACE FUNCTION diagnosis_reports_next_id() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
  UPDATE diagnosis_report_counter SET n = n + 1 WHERE id = 1 RETURNING n INTO NEW.id;
  IF NEW.id IS NULL THEN
    RAISE EXCEPTION 'diagnosis_report_counter has no row 1 (migration 0010 seeds it)';
  END IF;
  RETURN NEW;
END $$;
"""


def upgrade() -> None:
    op.create_table(
        "diagnosis_report_counter",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("n", sa.BigInteger(), nullable=False),
        sa.CheckConstraint("id = 1", name="ck_diagnosis_report_counter_one_row"),
        sa.PrimaryKeyConstraint("id"),
    )
    op.execute("INSERT INTO diagnosis_report_counter (id, n) SELECT 1, COALESCE(MAX(id), 0) FROM diagnosis_reports")
    if op.get_bind().dialect.name != "postgresql":
        return
    op.execute(PG_FUNCTION)
    op.execute("CREATE TRIGGER diagnosis_reports_commit_order BEFORE INSERT ON diagnosis_reports "
               "FOR EACH ROW EXECUTE FUNCTION diagnosis_reports_next_id()")
    op.execute("SELECT setval(pg_get_serial_sequence('diagnosis_reports', 'id'), "
               "GREATEST((SELECT n FROM diagnosis_report_counter), 1))")


def downgrade() -> None:
    if op.get_bind().dialect.name == "postgresql":
        op.execute("DROP TRIGGER IF EXISTS diagnosis_reports_commit_order ON diagnosis_reports")
        op.execute("DROP FUNCTION IF EXISTS diagnosis_reports_next_id()")
        op.execute("SELECT setval(pg_get_serial_sequence('diagnosis_reports', 'id'), "
                   "GREATEST((SELECT n FROM diagnosis_report_counter), 1))")
    op.drop_table("diagnosis_report_counter")
