"""Initial schema: runs, their gain changes and signal chunks, controller presets.

Revision ID: 0001
Revises:
Create Date: 2026-12-13 20:18:15.414178
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = '0001'
down_revision: str | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table('controller_preset',
    sa.Column('name', sa.String(length=100), nullable=False),
    sa.Column('controller_type', sa.String(length=40), nullable=False),
    sa.Column('gains', sa.JSON(), nullable=False),
    sa.Column('id', sa.Integer(), nullable=False),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_controller_preset')),
    sa.UniqueConstraint('name', name=op.f('uq_controller_preset_name'))
    )
    op.create_table('run',
    sa.Column('label', sa.String(length=200), nullable=True),
    sa.Column('tags', sa.JSON(), nullable=False),
    sa.Column('backend', sa.String(length=40), nullable=False),
    sa.Column('payload_g', sa.Integer(), nullable=True),
    sa.Column('controller_type', sa.String(length=40), nullable=False),
    sa.Column('gains', sa.JSON(), nullable=False),
    sa.Column('reference', sa.JSON(), nullable=False),
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('status', sa.Enum('running', 'completed', 'stopped', 'aborted', name='runstatus', native_enum=False, length=16), nullable=False),
    sa.Column('reason', sa.String(), nullable=True),
    sa.Column('started_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('ended_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('metrics', sa.JSON(), nullable=True),
    sa.Column('timing', sa.JSON(), nullable=True),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_run'))
    )
    with op.batch_alter_table('run', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_run_controller_type'), ['controller_type'], unique=False)
        batch_op.create_index(batch_op.f('ix_run_label'), ['label'], unique=False)
        batch_op.create_index(batch_op.f('ix_run_status'), ['status'], unique=False)

    op.create_table('run_gain_change',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('run_id', sa.Integer(), nullable=False),
    sa.Column('tick', sa.Integer(), nullable=False),
    sa.Column('controller_type', sa.String(length=40), nullable=False),
    sa.Column('gains', sa.JSON(), nullable=False),
    sa.ForeignKeyConstraint(['run_id'], ['run.id'], name=op.f('fk_run_gain_change_run_id_run'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_run_gain_change'))
    )
    with op.batch_alter_table('run_gain_change', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_run_gain_change_run_id'), ['run_id'], unique=False)

    op.create_table('run_signal_chunk',
    sa.Column('run_id', sa.Integer(), nullable=False),
    sa.Column('channel', sa.String(length=20), nullable=False),
    sa.Column('seq', sa.Integer(), nullable=False),
    sa.Column('data', sa.LargeBinary(), nullable=False),
    sa.ForeignKeyConstraint(['run_id'], ['run.id'], name=op.f('fk_run_signal_chunk_run_id_run'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('run_id', 'channel', 'seq', name=op.f('pk_run_signal_chunk'))
    )


def downgrade() -> None:
    op.drop_table('run_signal_chunk')
    with op.batch_alter_table('run_gain_change', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_run_gain_change_run_id'))

    op.drop_table('run_gain_change')
    with op.batch_alter_table('run', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_run_status'))
        batch_op.drop_index(batch_op.f('ix_run_label'))
        batch_op.drop_index(batch_op.f('ix_run_controller_type'))

    op.drop_table('run')
    op.drop_table('controller_preset')
