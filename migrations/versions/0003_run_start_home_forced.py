"""Runs say where they started, whether they were homed first and whether forced.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-15 17:40:00.000000
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = '0003'
down_revision: str | None = '0002'
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table('run', schema=None) as batch_op:
        batch_op.add_column(sa.Column('home_first', sa.Boolean(), server_default=sa.false(), nullable=False))
        batch_op.add_column(sa.Column('forced', sa.Boolean(), server_default=sa.false(), nullable=False))
        batch_op.add_column(sa.Column('start_angle_deg', sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('run', schema=None) as batch_op:
        batch_op.drop_column('start_angle_deg')
        batch_op.drop_column('forced')
        batch_op.drop_column('home_first')
