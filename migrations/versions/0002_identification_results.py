"""Identification results: experiment configuration, raw run, frequency response, fits.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-13 20:59:20.893792
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = '0002'
down_revision: str | None = '0001'
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table('identification',
    sa.Column('kind', sa.Enum('rigid', 'strain', 'friction', 'multisine', name='identificationkind', native_enum=False, length=16), nullable=False),
    sa.Column('payload_label', sa.String(length=100), nullable=False),
    sa.Column('payload_g', sa.Integer(), nullable=True),
    sa.Column('config', sa.JSON(), nullable=False),
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('run_id', sa.Integer(), nullable=True),
    sa.Column('status', sa.Enum('running', 'analysing', 'completed', 'cancelled', 'failed', name='identificationstatus', native_enum=False, length=16), nullable=False),
    sa.Column('progress', sa.Float(), nullable=False),
    sa.Column('error', sa.String(), nullable=True),
    sa.Column('experiment_s', sa.Float(), nullable=True),
    sa.Column('analysis_s', sa.Float(), nullable=True),
    sa.Column('frequency_response', sa.JSON(), nullable=True),
    sa.Column('parameters', sa.JSON(), nullable=True),
    sa.Column('residuals', sa.JSON(), nullable=True),
    sa.Column('goodness', sa.JSON(), nullable=True),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('ended_at', sa.DateTime(timezone=True), nullable=True),
    sa.ForeignKeyConstraint(['run_id'], ['run.id'], name=op.f('fk_identification_run_id_run'), ondelete='SET NULL'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_identification'))
    )
    with op.batch_alter_table('identification', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_identification_kind'), ['kind'], unique=False)
        batch_op.create_index(batch_op.f('ix_identification_payload_label'), ['payload_label'], unique=False)
        batch_op.create_index(batch_op.f('ix_identification_run_id'), ['run_id'], unique=False)
        batch_op.create_index(batch_op.f('ix_identification_status'), ['status'], unique=False)



def downgrade() -> None:
    with op.batch_alter_table('identification', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_identification_status'))
        batch_op.drop_index(batch_op.f('ix_identification_run_id'))
        batch_op.drop_index(batch_op.f('ix_identification_payload_label'))
        batch_op.drop_index(batch_op.f('ix_identification_kind'))

    op.drop_table('identification')
