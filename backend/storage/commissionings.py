"""Commissionings: one row per run of the one-action procedure that identifies a
payload (friction, Algorithm I, multisine), assembles its model, designs a controller on it
and verifies it against the model's prediction.

`results` fills step by step as each result arrives (friction, rigid, strain, model_id,
controller, predicted, measured, agreement, and per step its identification / run ids and
rig time); `model` is the assembled model (the `PlantModel.public()` form), stored once the
model step passed, and offered as `commissioned:<id>` only when the whole procedure completed.
"""

import enum
from datetime import datetime
from typing import Any

import sqlalchemy as sa
from sqlmodel import JSON, Field, Session, SQLModel, col, func, select

from backend.storage.models import UTCDateTime, utc_now


class CommissioningStatus(enum.StrEnum):
    running = "running"
    completed = "completed"
    failed = "failed"
    """A step failed or was rejected by the quality gate (`reason` says which and why)."""
    cancelled = "cancelled"


class CommissioningBase(SQLModel):
    payload_label: str = Field(max_length=100, index=True)
    verify_step_deg: float = Field(description="The verification run's step [deg]")


class Commissioning(CommissioningBase, table=True):
    id: int | None = Field(default=None, primary_key=True)
    status: CommissioningStatus = Field(
        default=CommissioningStatus.running,
        sa_type=sa.Enum(CommissioningStatus, native_enum=False, length=16),
        index=True,
    )
    step: str | None = Field(
        default=None, max_length=40, description="The step running, or the last one reached"
    )
    progress: float = Field(default=0.0, description="Fraction of the whole procedure done")
    eta_s: float | None = Field(default=None, description="Estimated time left [s]")
    results: dict[str, Any] = Field(default_factory=dict, sa_type=JSON)
    model: dict[str, Any] | None = Field(
        default=None, sa_type=JSON, description="The assembled model, once the model step passed"
    )
    reason: str | None = Field(default=None, description="Why it failed or was cancelled")
    rig_time_s: float = Field(default=0.0, description="Time the loop drove the arm [s]")
    created_at: datetime = Field(default_factory=utc_now, sa_type=UTCDateTime)
    ended_at: datetime | None = Field(default=None, sa_type=UTCDateTime)


class CommissioningPublic(CommissioningBase):
    id: int
    status: CommissioningStatus
    step: str | None
    progress: float
    eta_s: float | None
    results: dict[str, Any]
    model: dict[str, Any] | None
    reason: str | None
    rig_time_s: float
    created_at: datetime
    ended_at: datetime | None


FINAL_COMMISSIONING_STATUSES = (
    CommissioningStatus.completed,
    CommissioningStatus.failed,
    CommissioningStatus.cancelled,
)


def create_commissioning(session: Session, row: Commissioning) -> Commissioning:
    session.add(row)
    session.commit()
    session.refresh(row)
    return row


def update_commissioning(session: Session, commissioning_id: int, **values: Any) -> None:
    """Set `values` on the row; a final status also stamps `ended_at`."""
    row = session.get(Commissioning, commissioning_id)
    if row is None:
        raise KeyError(commissioning_id)
    for name, value in values.items():
        setattr(row, name, value)
    if values.get("status") in FINAL_COMMISSIONING_STATUSES and row.ended_at is None:
        row.ended_at = utc_now()
    session.add(row)
    session.commit()


def list_commissionings(
    session: Session,
    status: CommissioningStatus | None = None,
    limit: int = 50,
    offset: int = 0,
) -> tuple[list[Commissioning], int]:
    """Newest first, and the total count."""
    query = select(Commissioning)
    count = select(func.count()).select_from(Commissioning)
    if status is not None:
        query = query.where(col(Commissioning.status) == status)
        count = count.where(col(Commissioning.status) == status)
    rows = session.exec(
        query.order_by(col(Commissioning.created_at).desc(), col(Commissioning.id).desc())
        .offset(offset)
        .limit(limit)
    ).all()
    return list(rows), session.exec(count).one()


def completed_commissionings(session: Session) -> list[Commissioning]:
    """The completed ones (their models are offered), newest first."""
    rows, _ = list_commissionings(session, CommissioningStatus.completed, limit=1000)
    return [row for row in rows if row.model is not None]


def mark_unfinished_commissionings_failed(
    session: Session, reason: str = "interrupted: flexlab restarted"
) -> list[int]:
    """At start-up: commissionings a crash left running are failed."""
    rows = session.exec(
        select(Commissioning).where(col(Commissioning.status) == CommissioningStatus.running)
    ).all()
    for row in rows:
        row.status, row.reason, row.ended_at = CommissioningStatus.failed, reason, utc_now()
        session.add(row)
    session.commit()
    return sorted(row.id for row in rows)
