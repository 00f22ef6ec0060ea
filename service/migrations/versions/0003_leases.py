"""Leases of running jobs (replicas on one database) and the render state of a plan's plots.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-21
"""
import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("jobs") as b:
        b.add_column(sa.Column("claimed_by", sa.String(64), nullable=True))
        b.add_column(sa.Column("lease_expires", sa.DateTime(timezone=True), nullable=True))
        b.add_column(sa.Column("render_state", sa.String(16), nullable=True))
    op.create_index("ix_jobs_claimed_by", "jobs", ["claimed_by"])


def downgrade() -> None:
    op.drop_index("ix_jobs_claimed_by", "jobs")
    with op.batch_alter_table("jobs") as b:
        b.drop_column("render_state")
        b.drop_column("lease_expires")
        b.drop_column("claimed_by")
