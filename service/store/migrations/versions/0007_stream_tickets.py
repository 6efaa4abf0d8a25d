"""Short-lived, single-use stream tickets (SSE/WebSocket URLs carry a ticket, never a token)

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-18

Browsers cannot set headers on EventSource/WebSocket, so the credential of a stream goes in its URL,
where access logs, proxies and browser history keep it. A ticket is bought with a bearer token
(POST /api/v1/stream/tickets), lives 60 s, opens one stream, and dies with its token (revocation or
expiry). Stored hashed like tokens, in the database so any API replica can redeem it.
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "api_stream_tickets",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("ticket_hash", sa.String(length=128), nullable=False),
        sa.Column("token_id", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("expires_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("used_at", sa.DateTime(timezone=True), nullable=True),
        sa.ForeignKeyConstraint(["token_id"], ["api_tokens.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("ticket_hash"),
    )
    op.create_index("ix_api_stream_tickets_expires_at", "api_stream_tickets", ["expires_at"])


def downgrade() -> None:
    op.drop_index("ix_api_stream_tickets_expires_at", table_name="api_stream_tickets")
    op.drop_table("api_stream_tickets")
