"""Identification results: one row per experiment (rigid, strain, friction, multisine).

The experiment's configuration, the raw run it recorded (`run_id`, a run like any other),
its status and progress while it executes and is analysed, and the results: the measured
frequency-response points, the fitted parameters, their residuals and goodness of fit.
Families as in models.py: `IdentificationPublic` is the response, `Identification` the row.
"""

import enum
from datetime import datetime
from typing import Any

import sqlalchemy as sa
from sqlmodel import JSON, Field, Session, SQLModel, col, func, select

from backend.storage.commissionings import Commissioning, CommissioningStatus
from backend.storage.models import UTCDateTime, utc_now


class IdentificationKind(enum.StrEnum):
    rigid = "rigid"
    strain = "strain"
    friction = "friction"
    multisine = "multisine"


class IdentificationStatus(enum.StrEnum):
    running = "running"
    """The experiment executes on the worker."""
    analysing = "analysing"
    """The run is stored; the analysis runs in the process pool."""
    completed = "completed"
    cancelled = "cancelled"
    """The experiment was stopped before its end."""
    failed = "failed"
    """The experiment was aborted (E-stop, fault) or its analysis failed (`error` says why)."""
    rejected = "rejected"
    """The analysis ran but its fit failed the quality gate (`rejection_reasons` say why):
    no model is made of it unless an operator accepts it (`accepted_at`)."""


FINAL_STATUSES = (
    IdentificationStatus.completed,
    IdentificationStatus.cancelled,
    IdentificationStatus.failed,
    IdentificationStatus.rejected,
)


class IdentificationBase(SQLModel):
    kind: IdentificationKind = Field(
        sa_type=sa.Enum(IdentificationKind, native_enum=False, length=16), index=True
    )
    payload_label: str = Field(max_length=100, index=True)
    payload_g: int | None = Field(default=None, description="Tip payload [g], if known")
    config: dict[str, Any] = Field(
        default_factory=dict, sa_type=JSON, description="The experiment's parameters"
    )


class Identification(IdentificationBase, table=True):
    id: int | None = Field(default=None, primary_key=True)
    run_id: int | None = Field(
        default=None, foreign_key="run.id", ondelete="SET NULL", index=True, nullable=True
    )
    status: IdentificationStatus = Field(
        default=IdentificationStatus.running,
        sa_type=sa.Enum(IdentificationStatus, native_enum=False, length=16),
        index=True,
    )
    progress: float = 0.0
    error: str | None = None
    experiment_s: float | None = Field(default=None, description="Experiment time [s]")
    analysis_s: float | None = Field(default=None, description="Analysis time [s]")
    frequency_response: dict[str, Any] | None = Field(default=None, sa_type=JSON)
    parameters: dict[str, Any] | None = Field(default=None, sa_type=JSON)
    residuals: dict[str, Any] | None = Field(default=None, sa_type=JSON)
    goodness: dict[str, Any] | None = Field(default=None, sa_type=JSON)
    rejection_reasons: list[str] | None = Field(
        default=None, sa_type=JSON, description="Why the fit failed the quality gate"
    )
    accepted_at: datetime | None = Field(
        default=None, sa_type=UTCDateTime, description="When an operator accepted it, if rejected"
    )
    created_at: datetime = Field(default_factory=utc_now, sa_type=UTCDateTime)
    ended_at: datetime | None = Field(default=None, sa_type=UTCDateTime)


class IdentificationPublic(IdentificationBase):
    id: int
    run_id: int | None
    status: IdentificationStatus
    progress: float
    error: str | None
    experiment_s: float | None
    analysis_s: float | None
    frequency_response: dict[str, Any] | None
    parameters: dict[str, Any] | None
    residuals: dict[str, Any] | None
    goodness: dict[str, Any] | None
    rejection_reasons: list[str] | None
    accepted_at: datetime | None
    created_at: datetime
    ended_at: datetime | None


def create_identification(session: Session, row: Identification) -> Identification:
    session.add(row)
    session.commit()
    session.refresh(row)
    return row


def update_identification(session: Session, identification_id: int, **values: Any) -> None:
    """Set some columns of one identification (a final status also sets `ended_at`)."""
    row = session.get_one(Identification, identification_id)
    for key, value in values.items():
        setattr(row, key, value)
    if values.get("status") in FINAL_STATUSES:
        row.ended_at = utc_now()
    session.add(row)
    session.commit()


def list_identifications(
    session: Session,
    *,
    kind: IdentificationKind | None = None,
    payload_label: str | None = None,
    status: IdentificationStatus | None = None,
    limit: int = 50,
    offset: int = 0,
) -> tuple[list[Identification], int]:
    """One page, newest first, and how many match every filter given (all exact)."""
    conditions = []
    if kind is not None:
        conditions.append(col(Identification.kind) == kind)
    if payload_label is not None:
        conditions.append(col(Identification.payload_label) == payload_label)
    if status is not None:
        conditions.append(col(Identification.status) == status)
    total = session.exec(select(func.count()).select_from(Identification).where(*conditions)).one()
    page = session.exec(
        select(Identification)
        .where(*conditions)
        .order_by(col(Identification.created_at).desc(), col(Identification.id).desc())
        .offset(offset)
        .limit(limit)
    ).all()
    return list(page), total


def unoffered_ids(session: Session) -> set[int]:
    """The identifications of the commissionings that did not complete (running, failed,
    cancelled): a commissioning offers its results only once it completed."""
    ids: set[int] = set()
    for results in session.exec(
        select(Commissioning.results).where(
            col(Commissioning.status) != CommissioningStatus.completed
        )
    ).all():
        for step in (results or {}).get("steps", {}).values():
            if (step or {}).get("identification_id") is not None:
                ids.add(int(step["identification_id"]))
    return ids


def usable_by_label(session: Session) -> dict[str, list[Identification]]:
    """The identifications a model may be made of (completed, or rejected and accepted by
    an operator; none of a commissioning that did not complete), grouped by payload
    label, newest first within each."""
    unoffered = unoffered_ids(session)
    rows = session.exec(
        select(Identification)
        .where(
            sa.or_(
                col(Identification.status) == IdentificationStatus.completed,
                sa.and_(
                    col(Identification.status) == IdentificationStatus.rejected,
                    col(Identification.accepted_at).is_not(None),
                ),
            )
        )
        .order_by(col(Identification.created_at).desc(), col(Identification.id).desc())
    ).all()
    groups: dict[str, list[Identification]] = {}
    for row in rows:
        if row.id not in unoffered:
            groups.setdefault(row.payload_label, []).append(row)
    return groups


def mark_unfinished_identifications_failed(
    session: Session, reason: str = "interrupted: flexlab restarted"
) -> list[int]:
    """At start-up: identifications a crash left running or analysing are failed."""
    rows = session.exec(
        select(Identification).where(
            col(Identification.status).in_(
                [IdentificationStatus.running, IdentificationStatus.analysing]
            )
        )
    ).all()
    for row in rows:
        row.status, row.error, row.ended_at = IdentificationStatus.failed, reason, utc_now()
        session.add(row)
    session.commit()
    return sorted(row.id for row in rows)
