"""Probe angles of a machine's model

Revision ID: 0011
Revises: 0010
Create Date: 2026-12-24

``machine_models.probe_angles_deg`` (issue #14 in the service, #16): the measuring directions of the
machine's two probes [deg from its horizontal towards its vertical], e.g. [45, 135] for API 670
probes at +-45 deg from the vertical. The diagnosis resolves the archived x, y channels into the
machine's axes with them. NULL (every version bound before this migration): [0, 90], the
horizontal / vertical probes the diagnosis assumed until now.
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0011"
down_revision = "0010"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("machine_models") as batch:
        batch.add_column(sa.Column("probe_angles_deg", sa.JSON(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("machine_models") as batch:
        batch.drop_column("probe_angles_deg")
