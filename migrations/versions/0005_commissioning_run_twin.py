"""Commissioning: the one-action procedure's rows; the digital twin on each run;
signal channels up to 40 characters (the twin's `predicted_second_strain`).

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-21 16:22:23.363961
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = '0005'
down_revision: str | None = '0004'
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table('commissioning',
    sa.Column('payload_label', sa.String(length=100), nullable=False),
    sa.Column('verify_step_deg', sa.Float(), nullable=False),
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('status', sa.Enum('running', 'completed', 'failed', 'cancelled', name='commissioningstatus', native_enum=False, length=16), nullable=False),
    sa.Column('step', sa.String(length=40), nullable=True),
    sa.Column('progress', sa.Float(), nullable=False),
    sa.Column('eta_s', sa.Float(), nullable=True),
    sa.Column('results', sa.JSON(), nullable=False),
    sa.Column('model', sa.JSON(), nullable=True),
    sa.Column('reason', sa.String(), nullable=True),
    sa.Column('rig_time_s', sa.Float(), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('ended_at', sa.DateTime(timezone=True), nullable=True),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_commissioning'))
    )
    with op.batch_alter_table('commissioning', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_commissioning_payload_label'), ['payload_label'], unique=False)
        batch_op.create_index(batch_op.f('ix_commissioning_status'), ['status'], unique=False)

    with op.batch_alter_table('run', schema=None) as batch_op:
        batch_op.add_column(sa.Column('twin', sa.JSON(), nullable=True))

    with op.batch_alter_table('run_signal_chunk', schema=None) as batch_op:
        batch_op.alter_column('channel',
               existing_type=sa.VARCHAR(length=20),
               type_=sa.String(length=40),
               existing_nullable=False)



def downgrade() -> None:
    # Channels the older schema cannot hold (the twin's predictions) go first.
    op.execute("DELETE FROM run_signal_chunk WHERE LENGTH(channel) > 20")
    with op.batch_alter_table('run_signal_chunk', schema=None) as batch_op:
        batch_op.alter_column('channel',
               existing_type=sa.String(length=40),
               type_=sa.VARCHAR(length=20),
               existing_nullable=False)

    # Not recreated: on SQLite a copy-and-drop of `run` would cascade to its signal chunks.
    with op.batch_alter_table('run', schema=None, recreate='never') as batch_op:
        batch_op.drop_column('twin')

    with op.batch_alter_table('commissioning', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_commissioning_status'))
        batch_op.drop_index(batch_op.f('ix_commissioning_payload_label'))

    op.drop_table('commissioning')
