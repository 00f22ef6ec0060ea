"""Jobs and batches belong to the API key that submitted them; Idempotency-Keys per key.

Adds ``owner`` (SHA-256 of the submitting key, "" when the server has no keys) to ``jobs`` and
``batches`` and rewrites the stored idempotency keys as their scope, SHA-256 of owner and key
(service.store.idempotency_scope), which the unique columns now hold.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-21
"""
import hashlib

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def _scope(key: str) -> str:
    return hashlib.sha256(f"\n{key}".encode()).hexdigest()  # owner "": every job before keys had owners


def upgrade() -> None:
    for table in ("jobs", "batches"):
        op.add_column(table, sa.Column("owner", sa.String(64), nullable=False, server_default=""))
        conn = op.get_bind()
        t = sa.table(table, sa.column("id", sa.String), sa.column("idempotency_key", sa.String))
        for row_id, key in conn.execute(sa.select(t.c.id, t.c.idempotency_key).where(t.c.idempotency_key.is_not(None))):
            conn.execute(sa.update(t).where(t.c.id == row_id).values(idempotency_key=_scope(key)))
    op.create_index("ix_jobs_owner", "jobs", ["owner"])


def downgrade() -> None:
    op.drop_index("ix_jobs_owner", "jobs")
    with op.batch_alter_table("batches") as b:
        b.drop_column("owner")
    with op.batch_alter_table("jobs") as b:
        b.drop_column("owner")
