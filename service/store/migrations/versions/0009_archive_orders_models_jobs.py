"""Transient archive, order vectors, machine models and diagnosis jobs (issue #16)

Revision ID: 0009
Revises: 0008
Create Date: 2026-12-18

The service now keeps what a diagnosis needs: the samples of every captured startup and coastdown
(``window_samples``, compressed blobs on both backends), 1X/2X amplitude and phase per window and
channel (``window_orders``) with a slow-roll runout per point (``runouts``), the model each machine
is bound to (``machine_models``, versioned, never edited), and a queue of diagnoses, one per closed
run (``diagnosis_jobs``). ``runs.closed`` marks a finished run; ``diagnosis_reports.gain`` carries
the held-out gain of the named cause for fleet queries. Nothing existing is rewritten.
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0009"
down_revision = "0008"
branch_labels = None
depends_on = None

BigId = sa.BigInteger().with_variant(sa.Integer(), "sqlite")


def upgrade() -> None:
    with op.batch_alter_table("runs") as batch:
        batch.add_column(sa.Column("closed", sa.Boolean(), nullable=False, server_default=sa.false()))
    with op.batch_alter_table("diagnosis_reports") as batch:
        batch.add_column(sa.Column("gain", sa.Float(), nullable=True))

    op.create_table(
        "window_samples",
        sa.Column("id", BigId, nullable=False),
        sa.Column("window_id", sa.BigInteger(), nullable=False),
        sa.Column("machine_id", sa.Integer(), nullable=False),
        sa.Column("point_id", sa.Integer(), nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=True),
        sa.Column("kind", sa.String(length=16), nullable=False),
        sa.Column("t0_ns", sa.BigInteger(), nullable=False),
        sa.Column("fs", sa.Float(), nullable=False),
        sa.Column("n", sa.Integer(), nullable=False),
        sa.Column("channels", sa.JSON(), nullable=False),
        sa.Column("units", sa.JSON(), nullable=False),
        sa.Column("codec", sa.String(length=32), nullable=False),
        sa.Column("raw_bytes", sa.Integer(), nullable=False),
        sa.Column("data", sa.LargeBinary(), nullable=False),
        sa.ForeignKeyConstraint(["window_id"], ["windows.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["run_id"], ["runs.id"], ondelete="SET NULL"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("window_id", name="uq_window_samples_window"),
    )
    op.create_index("ix_window_samples_run", "window_samples", ["run_id", "t0_ns"])
    op.create_index("ix_window_samples_point_t", "window_samples", ["point_id", "t0_ns"])
    op.create_index("ix_window_samples_t", "window_samples", ["t0_ns"])

    op.create_table(
        "window_orders",
        sa.Column("id", BigId, nullable=False),
        sa.Column("window_id", sa.BigInteger(), nullable=False),
        sa.Column("machine_id", sa.Integer(), nullable=False),
        sa.Column("point_id", sa.Integer(), nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=True),
        sa.Column("t_ns", sa.BigInteger(), nullable=False),
        sa.Column("speed_rpm", sa.Float(), nullable=False),
        sa.Column("ok", sa.Boolean(), nullable=False),
        sa.Column("channel", sa.String(length=16), nullable=False),
        sa.Column("order_n", sa.Integer(), nullable=False),
        sa.Column("re", sa.Float(), nullable=False),
        sa.Column("im", sa.Float(), nullable=False),
        sa.Column("amp_m", sa.Float(), nullable=False),
        sa.Column("phase_rad", sa.Float(), nullable=False),
        sa.Column("amp_sd", sa.Float(), nullable=True),
        sa.Column("phase_sd", sa.Float(), nullable=True),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("window_id", "channel", "order_n", name="uq_window_orders_window_channel_order"),
    )
    op.create_index("ix_window_orders_run", "window_orders", ["run_id", "t_ns"])
    op.create_index("ix_window_orders_point_t", "window_orders", ["point_id", "t_ns"])

    op.create_table(
        "runouts",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("machine_id", sa.Integer(), nullable=False),
        sa.Column("point_id", sa.Integer(), nullable=False),
        sa.Column("channel", sa.String(length=16), nullable=False),
        sa.Column("order_n", sa.Integer(), nullable=False),
        sa.Column("re", sa.Float(), nullable=False),
        sa.Column("im", sa.Float(), nullable=False),
        sa.Column("speed_rpm", sa.Float(), nullable=True),
        sa.Column("n", sa.Integer(), nullable=False, server_default="0"),
        sa.Column("source", sa.String(length=16), nullable=False),
        sa.Column("set_by", sa.String(length=128), nullable=True),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["machine_id"], ["machines.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["point_id"], ["points.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("point_id", "channel", "order_n", name="uq_runouts_point_channel_order"),
    )

    op.create_table(
        "machine_models",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("machine_id", sa.Integer(), nullable=False),
        sa.Column("version", sa.Integer(), nullable=False),
        sa.Column("rig", sa.String(length=128), nullable=False),
        sa.Column("rig_toml", sa.Text(), nullable=True),
        sa.Column("calibration", sa.JSON(), nullable=True),
        sa.Column("calibration_runs", sa.JSON(), nullable=False),
        sa.Column("reference_run_id", sa.Integer(), nullable=True),
        sa.Column("active", sa.Boolean(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("created_by", sa.String(length=128), nullable=False),
        sa.Column("comment", sa.Text(), nullable=False),
        sa.ForeignKeyConstraint(["machine_id"], ["machines.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["reference_run_id"], ["runs.id"], ondelete="SET NULL"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("machine_id", "version", name="uq_machine_models_machine_version"),
    )
    op.create_index("ix_machine_models_active", "machine_models", ["machine_id", "active"])

    op.create_table(
        "diagnosis_jobs",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("machine_id", sa.Integer(), nullable=False),
        sa.Column("state", sa.String(length=16), nullable=False),
        sa.Column("attempts", sa.Integer(), nullable=False),
        sa.Column("model_version", sa.Integer(), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("started_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("finished_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("lease_owner", sa.String(length=128), nullable=True),
        sa.Column("lease_until", sa.DateTime(timezone=True), nullable=True),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column("report_id", sa.Integer(), nullable=True),
        sa.ForeignKeyConstraint(["run_id"], ["runs.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["machine_id"], ["machines.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["report_id"], ["diagnosis_reports.id"], ondelete="SET NULL"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("run_id", name="uq_diagnosis_jobs_run"),
    )
    op.create_index("ix_diagnosis_jobs_state", "diagnosis_jobs", ["state", "id"])
    op.create_index("ix_diagnosis_jobs_machine_state", "diagnosis_jobs", ["machine_id", "state"])


def downgrade() -> None:
    op.drop_index("ix_diagnosis_jobs_machine_state", table_name="diagnosis_jobs")
    op.drop_index("ix_diagnosis_jobs_state", table_name="diagnosis_jobs")
    op.drop_table("diagnosis_jobs")
    op.drop_index("ix_machine_models_active", table_name="machine_models")
    op.drop_table("machine_models")
    op.drop_table("runouts")
    op.drop_index("ix_window_orders_point_t", table_name="window_orders")
    op.drop_index("ix_window_orders_run", table_name="window_orders")
    op.drop_table("window_orders")
    op.drop_index("ix_window_samples_t", table_name="window_samples")
    op.drop_index("ix_window_samples_point_t", table_name="window_samples")
    op.drop_index("ix_window_samples_run", table_name="window_samples")
    op.drop_table("window_samples")
    with op.batch_alter_table("diagnosis_reports") as batch:
        batch.drop_column("gain")
    with op.batch_alter_table("runs") as batch:
        batch.drop_column("closed")
