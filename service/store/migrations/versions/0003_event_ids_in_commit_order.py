"""Alarm event ids in commit order

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-14

``alarm_events.id`` is the cursor of the event streams (SSE / WebSocket / REST ``since``): a reader
polls ``id > cursor``. With a sequence, ids are handed out when a row is inserted, not when its
transaction commits: writer A takes id 10, writer B takes 11 and commits first, a reader sees 11 and
moves its cursor past 10, which A commits a moment later and nobody ever delivers.

Fix at the source: on PostgreSQL a BEFORE INSERT trigger takes each new id from the one-row table
``alarm_event_counter`` (``UPDATE ... SET n = n + 1 RETURNING n``). The row lock that UPDATE takes
is held until the writer commits, so a second writer of events waits for it and gets the next id
only after the first one's rows are visible: ids become visible in increasing order, and every set
of ids a reader can see is a prefix of the final order. Only transactions that write events pay
(they serialise on the counter row from their first event to their commit). The trigger covers
every writer (ORM, Core executemany, operator actions) without their code knowing about it. The
column's sequence default stays (it is overwritten); ``ALTER TABLE alarm_events DISABLE TRIGGER
alarm_events_commit_order`` brings the old behaviour back (the tests use it to show the loss).

SQLite needs no trigger: a write transaction holds the database write lock from its first write to
its commit, so rowids are already assigned in commit order. The counter table exists there too so
both schemas have the same tables.
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None

PG_FUNCTION = """
CREATE OR REPLACE FUNCTION alarm_events_next_id() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
  UPDATE alarm_event_counter SET n = n + 1 WHERE id = 1 RETURNING n INTO NEW.id;
  IF NEW.id IS NULL THEN
    RAISE EXCEPTION 'alarm_event_counter has no row 1 (migration 0003 seeds it)';
  END IF;
  RETURN NEW;
END $$;
"""


def upgrade() -> None:
    op.create_table(
        "alarm_event_counter",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("n", sa.BigInteger(), nullable=False),
        sa.CheckConstraint("id = 1", name="ck_alarm_event_counter_one_row"),
        sa.PrimaryKeyConstraint("id"),
    )
    op.execute("INSERT INTO alarm_event_counter (id, n) SELECT 1, COALESCE(MAX(id), 0) FROM alarm_events")
    if op.get_bind().dialect.name != "postgresql":
        return
    op.execute(PG_FUNCTION)
    op.execute("CREATE TRIGGER alarm_events_commit_order BEFORE INSERT ON alarm_events "
               "FOR EACH ROW EXECUTE FUNCTION alarm_events_next_id()")
    # ids written by hand elsewhere must not collide with the sequence if the trigger is ever dropped
    op.execute("SELECT setval(pg_get_serial_sequence('alarm_events', 'id'), "
               "GREATEST((SELECT n FROM alarm_event_counter), 1))")


def downgrade() -> None:
    if op.get_bind().dialect.name == "postgresql":
        op.execute("DROP TRIGGER IF EXISTS alarm_events_commit_order ON alarm_events")
        op.execute("DROP FUNCTION IF EXISTS alarm_events_next_id()")
        op.execute("SELECT setval(pg_get_serial_sequence('alarm_events', 'id'), "
                   "GREATEST((SELECT n FROM alarm_event_counter), 1))")
    op.drop_table("alarm_event_counter")
