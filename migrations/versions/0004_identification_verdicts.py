"""Identification verdicts: why a fit failed the quality gate, and when it was accepted.

The `rejected` status needs no schema change: the status is a non-native enum (a string
of up to 16 characters without a CHECK constraint).

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-15 20:30:00.000000
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = '0004'
down_revision: str | None = '0003'
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table('identification', schema=None) as batch_op:
        batch_op.add_column(sa.Column('rejection_reasons', sa.JSON(), nullable=True))
        batch_op.add_column(sa.Column('accepted_at', sa.DateTime(timezone=True), nullable=True))


def downgrade() -> None:
    # The older schema knows no `rejected`: such rows become failed, with the reason.
    op.execute(
        "UPDATE identification SET status = 'failed',"
        " error = 'rejected by the quality gate' WHERE status = 'rejected'"
    )
    with op.batch_alter_table('identification', schema=None) as batch_op:
        batch_op.drop_column('accepted_at')
        batch_op.drop_column('rejection_reasons')
