"""initial schema

Revision ID: 0001
Revises:
Create Date: 2026-12-14

On PostgreSQL the pole table is range-partitioned on t_ns (weekly partitions are created on demand
by :func:`service.store.partitions.ensure_pole_partitions`; rows outside every partition land in
``poles_default``), with a BRIN index on time for fleet-wide windows, a btree (machine, point, time)
INCLUDE (f, zeta) for single-machine history and a (mode, zeta, time) btree for damping-floor scans.
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

POLE_COLUMNS = """
    id BIGSERIAL NOT NULL,
    window_id BIGINT NOT NULL,
    machine_id INTEGER NOT NULL,
    point_id INTEGER NOT NULL,
    t_ns BIGINT NOT NULL,
    speed_rpm DOUBLE PRECISION NOT NULL,
    ok BOOLEAN NOT NULL,
    channel VARCHAR(16) NOT NULL,
    mode INTEGER NOT NULL,
    f_hz DOUBLE PRECISION NOT NULL,
    zeta DOUBLE PRECISION NOT NULL,
    re DOUBLE PRECISION NOT NULL,
    im DOUBLE PRECISION NOT NULL,
    f_sd DOUBLE PRECISION NOT NULL,
    zeta_sd DOUBLE PRECISION NOT NULL,
    harmonic INTEGER NOT NULL,
    cov_z_rr DOUBLE PRECISION NOT NULL,
    cov_z_ri DOUBLE PRECISION NOT NULL,
    cov_z_ii DOUBLE PRECISION NOT NULL,
    cov_fz_ff DOUBLE PRECISION NOT NULL,
    cov_fz_fz DOUBLE PRECISION NOT NULL,
    cov_fz_zz DOUBLE PRECISION NOT NULL"""

revision = '0001'
down_revision = None
branch_labels = None
depends_on = None


def _create_poles() -> None:
    if op.get_bind().dialect.name == "postgresql":
        # The primary key of a partitioned table must contain the partition key.
        op.execute(f"CREATE TABLE poles ({POLE_COLUMNS},\n    PRIMARY KEY (id, t_ns)) PARTITION BY RANGE (t_ns)")
        op.execute("CREATE TABLE poles_default PARTITION OF poles DEFAULT")
        op.execute("CREATE INDEX ix_poles_machine_point_t ON poles (machine_id, point_id, t_ns) INCLUDE (f_hz, zeta)")
        op.execute("CREATE INDEX ix_poles_t ON poles USING brin (t_ns)")
        op.execute("CREATE INDEX ix_poles_mode_zeta_t ON poles (mode, zeta, t_ns) INCLUDE (machine_id, ok)")
        return
    op.execute(f"CREATE TABLE poles ({POLE_COLUMNS.replace('BIGSERIAL', 'INTEGER')},\n    PRIMARY KEY (id))")
    op.create_index("ix_poles_machine_point_t", "poles", ["machine_id", "point_id", "t_ns"])
    op.create_index("ix_poles_t", "poles", ["t_ns"])
    op.create_index("ix_poles_mode_zeta_t", "poles", ["mode", "zeta", "t_ns"])


def upgrade() -> None:
    op.create_table('api_tokens',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('name', sa.String(length=128), nullable=False),
    sa.Column('token_hash', sa.String(length=128), nullable=False),
    sa.Column('role', sa.String(length=16), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('expires_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('revoked_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('last_used_at', sa.DateTime(timezone=True), nullable=True),
    sa.CheckConstraint("role IN ('viewer','operator','engineer','admin')", name='ck_api_tokens_role'),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('token_hash')
    )
    _create_poles()
    op.create_table('sites',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('name', sa.String(length=64), nullable=False),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('name')
    )
    op.create_table('machines',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('site_id', sa.Integer(), nullable=False),
    sa.Column('name', sa.String(length=64), nullable=False),
    sa.Column('type', sa.String(length=64), nullable=True),
    sa.ForeignKeyConstraint(['site_id'], ['sites.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('site_id', 'name', name='uq_machines_site_name')
    )
    op.create_table('alarm_rules',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('machine_id', sa.Integer(), nullable=True),
    sa.Column('name', sa.String(length=128), nullable=False),
    sa.Column('kind', sa.String(length=32), nullable=False),
    sa.Column('enabled', sa.Boolean(), nullable=False),
    sa.Column('spec', sa.JSON(), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('updated_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['machine_id'], ['machines.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id')
    )
    op.create_table('points',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('machine_id', sa.Integer(), nullable=False),
    sa.Column('name', sa.String(length=64), nullable=False),
    sa.ForeignKeyConstraint(['machine_id'], ['machines.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('machine_id', 'name', name='uq_points_machine_name')
    )
    op.create_table('reference_classes',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('machine_id', sa.Integer(), nullable=True),
    sa.Column('name', sa.String(length=128), nullable=False),
    sa.Column('features', sa.JSON(), nullable=False),
    sa.Column('mean', sa.JSON(), nullable=False),
    sa.Column('cov', sa.JSON(), nullable=False),
    sa.Column('n', sa.Integer(), nullable=False),
    sa.Column('source', sa.String(length=256), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['machine_id'], ['machines.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('machine_id', 'name', name='uq_reference_classes_machine_name')
    )
    op.create_table('runs',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('machine_id', sa.Integer(), nullable=False),
    sa.Column('run_key', sa.String(length=128), nullable=False),
    sa.Column('state', sa.String(length=16), nullable=False),
    sa.Column('t_start_ns', sa.BigInteger(), nullable=False),
    sa.Column('t_end_ns', sa.BigInteger(), nullable=False),
    sa.Column('rpm_min', sa.Float(), nullable=False),
    sa.Column('rpm_max', sa.Float(), nullable=False),
    sa.ForeignKeyConstraint(['machine_id'], ['machines.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('machine_id', 'run_key', name='uq_runs_machine_key')
    )
    op.create_table('alarms',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('rule_id', sa.Integer(), nullable=False),
    sa.Column('machine_id', sa.Integer(), nullable=False),
    sa.Column('point_id', sa.Integer(), nullable=False),
    sa.Column('channel', sa.String(length=16), nullable=False),
    sa.Column('state', sa.String(length=24), nullable=False),
    sa.Column('level', sa.String(length=8), nullable=True),
    sa.Column('condition', sa.JSON(), nullable=False),
    sa.Column('value', sa.Float(), nullable=True),
    sa.Column('class_name', sa.String(length=128), nullable=True),
    sa.Column('shelved_until', sa.DateTime(timezone=True), nullable=True),
    sa.Column('active_since', sa.DateTime(timezone=True), nullable=True),
    sa.Column('acked_by', sa.String(length=128), nullable=True),
    sa.Column('acked_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('updated_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['machine_id'], ['machines.id'], ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['point_id'], ['points.id'], ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['rule_id'], ['alarm_rules.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('rule_id', 'point_id', 'channel', name='uq_alarms_rule_source')
    )
    with op.batch_alter_table('alarms', schema=None) as batch_op:
        batch_op.create_index('ix_alarms_machine_state', ['machine_id', 'state'], unique=False)

    op.create_table('diagnosis_reports',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('machine_id', sa.Integer(), nullable=False),
    sa.Column('run_id', sa.Integer(), nullable=True),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('kind', sa.String(length=32), nullable=False),
    sa.Column('cause', sa.String(length=128), nullable=True),
    sa.Column('summary', sa.Text(), nullable=False),
    sa.Column('body', sa.JSON(), nullable=False),
    sa.ForeignKeyConstraint(['machine_id'], ['machines.id'], ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['run_id'], ['runs.id'], ondelete='SET NULL'),
    sa.PrimaryKeyConstraint('id')
    )
    with op.batch_alter_table('diagnosis_reports', schema=None) as batch_op:
        batch_op.create_index('ix_diagnosis_reports_machine', ['machine_id', 'created_at'], unique=False)

    op.create_table('mode_tracks',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('machine_id', sa.Integer(), nullable=False),
    sa.Column('point_id', sa.Integer(), nullable=False),
    sa.Column('channel', sa.String(length=16), nullable=False),
    sa.Column('mode', sa.Integer(), nullable=False),
    sa.Column('label', sa.String(length=64), nullable=True),
    sa.Column('harmonic', sa.Integer(), nullable=False),
    sa.Column('first_t_ns', sa.BigInteger(), nullable=False),
    sa.Column('last_t_ns', sa.BigInteger(), nullable=False),
    sa.Column('n', sa.Integer(), nullable=False),
    sa.Column('f_sum', sa.Float(), nullable=False),
    sa.Column('zeta_sum', sa.Float(), nullable=False),
    sa.ForeignKeyConstraint(['machine_id'], ['machines.id'], ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['point_id'], ['points.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('point_id', 'channel', 'mode', name='uq_mode_tracks_point_channel_mode')
    )
    op.create_table('windows',
    sa.Column('id', sa.BigInteger().with_variant(sa.Integer(), 'sqlite'), nullable=False),
    sa.Column('point_id', sa.Integer(), nullable=False),
    sa.Column('seq', sa.BigInteger(), nullable=False),
    sa.Column('t0_ns', sa.BigInteger(), nullable=False),
    sa.Column('t1_ns', sa.BigInteger(), nullable=False),
    sa.Column('speed_rpm', sa.Float(), nullable=False),
    sa.Column('state', sa.String(length=16), nullable=False),
    sa.Column('quality', sa.JSON(), nullable=False),
    sa.Column('ok', sa.Boolean(), nullable=False),
    sa.Column('run_id', sa.Integer(), nullable=True),
    sa.ForeignKeyConstraint(['point_id'], ['points.id'], ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['run_id'], ['runs.id'], ondelete='SET NULL'),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('point_id', 'seq', name='uq_windows_point_seq')
    )
    with op.batch_alter_table('windows', schema=None) as batch_op:
        batch_op.create_index('ix_windows_t0', ['t0_ns'], unique=False)

    op.create_table('alarm_events',
    sa.Column('id', sa.BigInteger().with_variant(sa.Integer(), 'sqlite'), nullable=False),
    sa.Column('alarm_id', sa.Integer(), nullable=False),
    sa.Column('rule_id', sa.Integer(), nullable=False),
    sa.Column('machine_id', sa.Integer(), nullable=False),
    sa.Column('t', sa.DateTime(timezone=True), nullable=False),
    sa.Column('event', sa.String(length=24), nullable=False),
    sa.Column('from_state', sa.String(length=24), nullable=False),
    sa.Column('to_state', sa.String(length=24), nullable=False),
    sa.Column('level', sa.String(length=8), nullable=True),
    sa.Column('value', sa.Float(), nullable=True),
    sa.Column('class_name', sa.String(length=128), nullable=True),
    sa.Column('user', sa.String(length=128), nullable=True),
    sa.Column('comment', sa.Text(), nullable=True),
    sa.Column('message', sa.Text(), nullable=False),
    sa.ForeignKeyConstraint(['alarm_id'], ['alarms.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id')
    )
    with op.batch_alter_table('alarm_events', schema=None) as batch_op:
        batch_op.create_index('ix_alarm_events_alarm', ['alarm_id'], unique=False)
        batch_op.create_index('ix_alarm_events_machine', ['machine_id', 'id'], unique=False)



def downgrade() -> None:
    with op.batch_alter_table('alarm_events', schema=None) as batch_op:
        batch_op.drop_index('ix_alarm_events_machine')
        batch_op.drop_index('ix_alarm_events_alarm')

    op.drop_table('alarm_events')
    with op.batch_alter_table('windows', schema=None) as batch_op:
        batch_op.drop_index('ix_windows_t0')

    op.drop_table('windows')
    op.drop_table('mode_tracks')
    with op.batch_alter_table('diagnosis_reports', schema=None) as batch_op:
        batch_op.drop_index('ix_diagnosis_reports_machine')

    op.drop_table('diagnosis_reports')
    with op.batch_alter_table('alarms', schema=None) as batch_op:
        batch_op.drop_index('ix_alarms_machine_state')

    op.drop_table('alarms')
    op.drop_table('runs')
    op.drop_table('reference_classes')
    op.drop_table('points')
    op.drop_table('alarm_rules')
    op.drop_table('machines')
    op.drop_table('sites')
    op.drop_table('poles')
    op.drop_table('api_tokens')
